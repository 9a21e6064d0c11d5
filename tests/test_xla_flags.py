"""The default XLA flags: the CPU fusion flag only where jaxlib knows it, and the user's XLA_FLAGS win."""
import pytest

from urlb_jax import xla_flags


@pytest.mark.parametrize("version, expected", [
    ((0, 10), xla_flags.CPU_FUSION_FLAG),  # this machine's jaxlib 0.10.2 accepts it (the suite runs with it)
    ((0, 11), ""),  # jaxlib 0.11.2 aborts on it as an unknown flag (GPU machine, 2026-12-15)
    (None, ""),  # no jaxlib installed
])
def test_default_flags_follow_jaxlib(monkeypatch, version, expected):
    monkeypatch.setattr(xla_flags, "jaxlib_version", lambda: version)
    assert xla_flags.default_flags() == expected


def test_set_defaults_keeps_the_users_flags(monkeypatch):
    monkeypatch.setattr(xla_flags, "jaxlib_version", lambda: (0, 10))
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    xla_flags.set_defaults()
    import os

    assert os.environ["XLA_FLAGS"] == "--xla_force_host_platform_device_count=2"
    monkeypatch.delenv("XLA_FLAGS")
    xla_flags.set_defaults()
    assert os.environ["XLA_FLAGS"] == xla_flags.CPU_FUSION_FLAG


def test_this_jaxlib_version_parses():
    version = xla_flags.jaxlib_version()
    assert version is not None and version >= (0, 4)


@pytest.mark.parametrize("version, expected", [((0, 10), ("16", "1")), ((0, 11), (None, None))])
def test_thread_defaults_only_where_the_batched_init_deadlock_was_seen(monkeypatch, version, expected):
    import os

    monkeypatch.setattr(xla_flags, "jaxlib_version", lambda: version)
    monkeypatch.delenv("NPROC", raising=False)
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    xla_flags.set_defaults()
    assert (os.environ.get("NPROC"), os.environ.get("OPENBLAS_NUM_THREADS")) == expected
    monkeypatch.setenv("NPROC", "4")
    xla_flags.set_defaults()
    assert os.environ["NPROC"] == "4"  # the user's setting wins
