import os

from urlb_jax import xla_flags  # no jax computation yet

# XLA:CPU's fusion emitters blow up on deep kinematic chains (jaco, depth 12): urlb_jax/xla_flags.py.
xla_flags.set_defaults()
# Before jax starts: on jaxlib 0.10.2 a batched init (LAPACK QR vmapped over seeds) can deadlock XLA:CPU's
# intra-op pool when it has one thread per core (seen here in test_pipeline and test_distributed; gdb trace
# and details in docs/DISTRIBUTED.md). A larger pool and single-threaded OpenBLAS avoid it.
os.environ.setdefault("NPROC", "16")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
# Compiled executables are cached on disk, so a test's subprocess (or a second CI step) reuses them.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "urlb_jax_xla"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "2")

import jax  # noqa: E402
import pytest  # noqa: E402


def pytest_collection_modifyitems(config, items):
    if any(d.platform == "gpu" for d in jax.devices()):
        return
    skip = pytest.mark.skip(reason="needs a GPU")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip)
