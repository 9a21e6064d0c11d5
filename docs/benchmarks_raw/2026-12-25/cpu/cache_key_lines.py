"""Does a function's source location enter jax's persistent-cache key? (eighty-second session, docs/BENCHMARKS.md)

The same function, defined at two different line numbers, is jitted under one persistent cache in two processes; the
second prints whether it found the first's entry. Run: `python docs/benchmarks_raw/2026-12-25/cpu/cache_key_lines.py`
(XLA caches off, as scripts/gpu/run_stages.sh sets them)."""
import os
import subprocess
import sys
import tempfile

CHILD = '''
import os, sys, jax, jax.numpy as jnp
jax.config.update("jax_compilation_cache_dir", sys.argv[2])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
if sys.argv[1] == "first":
    def f(x):
        return jnp.sin(x) * 2 + 1
else:



    def f(x):  # three lines further down
        return jnp.sin(x) * 2 + 1
before = set(os.listdir(sys.argv[2]))
jax.jit(f)(jnp.ones(3)).block_until_ready()
print(sys.argv[1], "jit_f entries:", sorted(n for n in os.listdir(sys.argv[2]) if n.startswith("jit_f-")),
      "new:", sorted(n for n in set(os.listdir(sys.argv[2])) - before if n.startswith("jit_f-")))
'''

with tempfile.TemporaryDirectory() as cache:
    env = dict(os.environ, JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES="none", JAX_PLATFORMS="cpu")
    for which in ("first", "second"):
        out = subprocess.run([sys.executable, "-c", CHILD, which, cache], env=env, capture_output=True, text=True)
        print(out.stdout.strip() or out.stderr[-2000:])
