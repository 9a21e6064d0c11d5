"""The XLA flags urlb-jax sets by default. Call `set_defaults()` before jax's first computation: XLA reads
XLA_FLAGS when its backend starts, not when jax is imported.

XLA:CPU's fusion emitters blow up compile times on deep kinematic chains (jaco, depth 12:
../shared/MJX.md §3.2). jaxlib 0.10 has a flag that turns them off. jaxlib 0.11.2 (the GPU machine's, 2026-12-15)
aborts at start-up on it ("Unknown flag in XLA_FLAGS"), so it is set only where jaxlib is older than 0.11.

jaxlib 0.10's XLA:CPU can also deadlock in a batched init (LAPACK QR vmapped over seeds) when its intra-op pool
has one thread per core (docs/DISTRIBUTED.md, "Known wrinkle"); NPROC=16 and OPENBLAS_NUM_THREADS=1 avoid it, so
`set_defaults` sets them there too (the tests always did; scripts did not, and a re-sent smoke run hung).
"""
from __future__ import annotations

import importlib.metadata
import os
import re

CPU_FUSION_FLAG = "--xla_cpu_use_fusion_emitters=false"
_LAST_JAXLIB_WITH_FLAG = (0, 10)  # newest minor release where the flag is known to be accepted


def jaxlib_version() -> tuple[int, int] | None:
    try:
        text = importlib.metadata.version("jaxlib")
    except importlib.metadata.PackageNotFoundError:
        return None
    major, minor = (int(x) for x in re.findall(r"\d+", text)[:2])
    return major, minor


def default_flags() -> str:
    """The XLA_FLAGS urlb-jax wants for this jaxlib ("" if none)."""
    version = jaxlib_version()
    return CPU_FUSION_FLAG if version is not None and version <= _LAST_JAXLIB_WITH_FLAG else ""


def set_defaults() -> None:
    """Sets XLA_FLAGS to `default_flags()` unless XLA_FLAGS is already set (the user's flags win), and on
    jaxlib <= 0.10 the thread settings that avoid its batched-init deadlock (unless already set)."""
    flags = default_flags()
    if flags:
        os.environ.setdefault("XLA_FLAGS", flags)
    version = jaxlib_version()
    if version is not None and version <= _LAST_JAXLIB_WITH_FLAG:
        os.environ.setdefault("NPROC", "16")  # the intra-op pool size XLA:CPU reads at start-up
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
