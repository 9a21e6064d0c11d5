"""scripts/gpu/run_stages.sh without a GPU (DRY_RUN=1): each stage name turns into a command whose flags parse and
validate, so that a device call (scarce) is never spent on a stage name that fails at once; and the compile cache
packed on one machine (PACK_CACHE=1) is unpacked and hit on the next."""
import os
import shlex
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

from envs import jaco, quadruped, walker
from urlb_jax import cli

ROOT = Path(__file__).resolve().parents[1]
EPISODE_FRAMES = {"walker": walker.EPISODE_FRAMES, "quadruped": quadruped.EPISODE_FRAMES, "jaco": jaco.EPISODE_FRAMES}


def _dry_run(out, *stages, **env_vars) -> subprocess.CompletedProcess:
    # a cache folder of its own, so that a dry run never touches runs/ of the checkout
    env = dict(os.environ, DRY_RUN="1", OUT=str(out), JAX_COMPILATION_CACHE_DIR=str(out / "jax_cache"),
               CACHE_CARRY_DIR=str(out / "no_carry"))
    env.update(env_vars)
    return subprocess.run(["bash", "scripts/gpu/run_stages.sh", *stages], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=60)


def _pipeline_configs(stdout: str) -> dict:
    """{run dir: PipelineConfig} of every finetune.py / pretrain.py command the dry run printed."""
    configs = {}
    for line in stdout.splitlines():
        if not line.startswith("DRY_RUN: python scripts/"):
            continue
        argv = shlex.split(line)[3:]  # after "DRY_RUN: python scripts/X.py"
        if "--snapshot" in argv:  # finetune.py's own flag
            i = argv.index("--snapshot")
            del argv[i:i + 2]
        argv = [a for a in argv if a != "--then-finetune"]  # pretrain.py's own flag
        cfg, known = cli.parse("test", argv)
        configs[known.out] = cfg.validate(EPISODE_FRAMES.get(cfg.domain, 1000))  # validate names a bad domain
    return configs


def test_score_stage_names_become_valid_commands(tmp_path):
    stages = ["scores_jaco_reach_top_left_reach_bottom_right", "scores_walker_walk_run", "e1_walker_flip",
              "e8_jaco_reach_top_left", "dmc16_walker_run", "f32_walker_run", "urlb16_quadruped",
              "pix_walker_stand_6x5", "pixmap_walker_walk_5x3", "pixe1_walker_flip_1x5", "pre_walker_icm_1x5"]
    result = _dry_run(tmp_path, *stages)
    assert result.returncode == 0, result.stdout + result.stderr
    cfgs = _pipeline_configs(result.stdout)
    assert sorted(cfgs) == sorted(f"runs/{s}" for s in stages)
    jaco_cfg = cfgs["runs/scores_jaco_reach_top_left_reach_bottom_right"]
    assert jaco_cfg.tasks == ("reach_top_left", "reach_bottom_right")  # jaco's task names keep their underscores
    assert cfgs["runs/scores_walker_walk_run"].tasks == ("walk", "run")
    assert cfgs["runs/e1_walker_flip"].num_envs == 1 and cfgs["runs/scores_walker_walk_run"].num_envs == 16
    assert (cfgs["runs/e8_jaco_reach_top_left"].num_envs, cfgs["runs/e8_jaco_reach_top_left"].tasks) == \
        (8, ("reach_top_left",))
    assert cfgs["runs/dmc16_walker_run"].physics == "dmc"
    assert cfgs["runs/f32_walker_run"].ddpg.matmul_precision == "float32"
    assert cfgs["runs/urlb16_quadruped"].sample_running_episodes is False
    assert len(cfgs["runs/urlb16_quadruped"].tasks) == 4
    pix = cfgs["runs/pix_walker_stand_6x5"]
    assert (pix.obs_type, pix.tasks, pix.seed, pix.num_seeds) == ("pixels", ("stand",), 6, 5)
    assert pix.ddpg.conv_impl == "lax"  # the conv of the pixel scores so far (auto is lax_map off CPU now)
    pixmap = cfgs["runs/pixmap_walker_walk_5x3"]
    assert (pixmap.obs_type, pixmap.tasks, pixmap.seed, pixmap.num_seeds) == ("pixels", ("walk",), 5, 3)
    assert pixmap.ddpg.conv_impl == "lax_map"
    pix_e1 = cfgs["runs/pixe1_walker_flip_1x5"]  # URLB's one env per seed, so the replay samples finished episodes
    assert (pix_e1.obs_type, pix_e1.num_envs, pix_e1.tasks, pix_e1.seed, pix_e1.num_seeds) == \
        ("pixels", 1, ("flip",), 1, 5)
    assert pix_e1.ddpg.conv_impl == "lax_map" and not pix_e1.samples_running_episodes
    pre = cfgs["runs/pre_walker_icm_1x5"]
    assert (pre.method, pre.seed, pre.num_seeds, pre.pretrain_frames) == ("icm", 1, 5, 500_000)
    # From-scratch stages save only to stop, at the end and to time a save (a 100k-frame run is 10 chunks): a save
    # a chunk cost 9-15% of a pixel chunk (2026-12-24); pre-training keeps a save a chunk.
    assert {c.checkpoint_every_chunks for k, c in cfgs.items() if not k.startswith("runs/pre_")} == {10}
    assert pre.checkpoint_every_chunks == 1


def test_flag_halves_run_the_command_without_then_with_the_flags(tmp_path):
    result = _dry_run(tmp_path, "envs_cmdbuf")
    assert result.returncode == 0, result.stdout + result.stderr
    runs = [line for line in result.stdout.splitlines() if line.startswith("DRY_RUN: env ")]
    assert len(runs) == 2
    off, on = (shlex.split(line)[2:] for line in runs)
    assert "XLA_FLAGS=" in off and "JAX_ENABLE_COMPILATION_CACHE=false" in off
    flags = next(a for a in on if a.startswith("XLA_FLAGS=")).split("=", 1)[1].split(",")
    assert "WHILE" in flags and "CONDITIONAL" in flags
    assert off[off.index("python"):-2] == on[on.index("python"):-2]  # the same command (--out differs)


def test_jaco_hessian_stage_times_both_hessians_at_the_finetune_batch(tmp_path):
    result = _dry_run(tmp_path, "envs_jaco_hessian", "profile_jaco")
    assert result.returncode == 0, result.stdout + result.stderr
    bench, profile = (shlex.split(line)[1:] for line in result.stdout.splitlines() if line.startswith("DRY_RUN:"))
    assert bench[bench.index("--hessian") + 1] == "both"
    for cmd in (bench, profile):
        sizes = cmd.index("--batch-sizes")
        assert cmd[sizes + 1:sizes + 3] == ["16", "160"]  # 160: the fine-tune's 10 learners x 16 envs


@pytest.mark.parametrize("variable", ["CMDBUF_FLAGS"])
def test_the_scripts_xla_flags_are_known_to_this_jaxlib(variable):
    """A misspelt flag aborts jax at start-up ("Unknown flag in XLA_FLAGS"): caught here, not on the device. Its
    jaxlib is newer (0.11.2 in 2026-12): a flag it dropped still fails there, as the LLVM-parallelism flag
    did in the sixtieth session."""
    script = (ROOT / "scripts/gpu/run_stages.sh").read_text()
    line = next(x for x in script.splitlines() if x.startswith(f"{variable}="))
    flags = shlex.split(line.split("=", 1)[1])[0]
    env = dict(os.environ, XLA_FLAGS=flags, JAX_PLATFORMS="cpu")
    probe = subprocess.run([sys.executable, "-c", "import jax; jax.numpy.ones(1).block_until_ready()"], env=env,
                           capture_output=True, text=True, timeout=120)
    assert probe.returncode == 0, probe.stderr[-2000:]


def test_unknown_stage_fails_the_call(tmp_path):
    result = _dry_run(tmp_path, "scores_walker_run", "nonsense")
    assert result.returncode == 2
    assert "unknown stage nonsense" in result.stdout
    assert "DRY_RUN: python scripts/finetune.py" in result.stdout  # the known stage still printed its command


@pytest.mark.parametrize("stage, error", [("scores_jaco_reach_top", "unknown tasks"),
                                          ("scores_walker_sprint", "unknown tasks"),
                                          ("scores_walkr_run", "unknown domain")])
def test_bad_stage_name_is_caught_by_the_dry_run(tmp_path, stage, error):
    result = _dry_run(tmp_path, stage)
    with pytest.raises(ValueError, match=error):
        _pipeline_configs(result.stdout)


def test_compile_cache_packed_on_one_machine_is_unpacked_on_the_next(tmp_path):
    """PACK_CACHE=1 packs the compile cache into $OUT; a later call finds it in the carried folder and unpacks it
    into its own (empty) cache, entry for entry."""
    first_cache, carried, next_cache = tmp_path / "cache1", tmp_path / "carry", tmp_path / "cache2"
    first_cache.mkdir()
    entries = {"jit_finetune_block-abc123": os.urandom(3000), "jit_evaluate-def456": b"x" * 5000}
    for name, data in entries.items():
        (first_cache / name).write_bytes(data)
    out1 = tmp_path / "out1"
    packed = _dry_run(out1, "scores_walker_run", PACK_CACHE="1", JAX_COMPILATION_CACHE_DIR=str(first_cache),
                      CACHE_CARRY_DIR=str(carried))
    assert packed.returncode == 0, packed.stdout + packed.stderr
    assert "jax cache: 2 of 2 new entries kept" in packed.stdout
    carried.mkdir()
    (carried / "jax_cache.tar").write_bytes((out1 / "jax_cache.tar").read_bytes())
    unpacked = _dry_run(tmp_path / "out2", "scores_walker_run", JAX_COMPILATION_CACHE_DIR=str(next_cache),
                        CACHE_CARRY_DIR=str(carried))
    assert "unpacked 2 cache entries" in unpacked.stdout
    assert {p.name: p.read_bytes() for p in next_cache.iterdir()} == entries
    assert not (tmp_path / "out2" / "jax_cache.tar").exists()  # packed only when asked


def test_compile_cache_over_the_size_limit_keeps_the_largest_entries_that_fit(tmp_path):
    cache = tmp_path / "cache"
    cache.mkdir()
    for name, kib in (("jit_train-0", 600), ("jit_eval-1", 300), ("jit_small-2", 200)):
        (cache / name).write_bytes(os.urandom(kib * 1024))
    result = _dry_run(tmp_path / "out", "scores_walker_run", PACK_CACHE="1", PACK_CACHE_MAX_MIB="1",
                      JAX_COMPILATION_CACHE_DIR=str(cache))
    assert "jax cache: 2 of 3 new entries kept, 900 KiB" in result.stdout
    assert "left out: jit_small-2 (200 KiB)" in result.stdout
    with tarfile.open(tmp_path / "out" / "jax_cache.tar") as tar:
        assert sorted(tar.getnames()) == ["jit_eval-1", "jit_train-0"]  # 600 + 300 KiB fit 1 MiB, + 200 would not
    empty = _dry_run(tmp_path / "out0", "scores_walker_run", PACK_CACHE="1", PACK_CACHE_MAX_MIB="0",
                     JAX_COMPILATION_CACHE_DIR=str(cache))
    assert "jax cache: 0 of 3 new entries kept" in empty.stdout
    assert not (tmp_path / "out0" / "jax_cache.tar").exists()


def test_entries_carried_in_are_not_packed_again(tmp_path):
    """A later session packs only what it compiled itself: the carried entries are in .jax_cache_carry already."""
    carried, cache = tmp_path / "carry", tmp_path / "cache"
    carried.mkdir()
    old = tmp_path / "old"
    old.mkdir()
    (old / "jit_evaluate-1").write_bytes(os.urandom(4000))
    with tarfile.open(carried / "jax_cache_earlier.tar", "w") as tar:
        tar.add(old / "jit_evaluate-1", arcname="jit_evaluate-1")
    cache.mkdir()
    (cache / "jit_train-2").write_bytes(os.urandom(6000))  # compiled in this call
    result = _dry_run(tmp_path / "out", "scores_walker_run", PACK_CACHE="1", JAX_COMPILATION_CACHE_DIR=str(cache),
                      CACHE_CARRY_DIR=str(carried))
    assert "unpacked 1 cache entries" in result.stdout
    assert "jax cache: 1 of 1 new entries kept" in result.stdout and "1 carried in, not packed again" in result.stdout
    with tarfile.open(tmp_path / "out" / "jax_cache.tar") as tar:
        assert tar.getnames() == ["jit_train-2"]


def test_a_cache_over_one_file_comes_back_in_parts_and_unpacks_whole(tmp_path):
    """Over 15.5 MiB the tar is split into 15 MiB parts ($OUT returns files of at most 16 MiB); the parts, carried
    under a name of their own, unpack into the same entries."""
    cache = tmp_path / "cache"
    cache.mkdir()
    entries = {"jit_train-0": os.urandom(12 * 2**20), "jit_eval-1": os.urandom(6 * 2**20)}
    for name, data in entries.items():
        (cache / name).write_bytes(data)
    out = tmp_path / "out"
    result = _dry_run(out, "scores_walker_run", PACK_CACHE="1", PACK_CACHE_MAX_MIB="20",
                      JAX_COMPILATION_CACHE_DIR=str(cache))
    assert "jax cache: 2 of 2 new entries kept" in result.stdout and "split into 2 parts" in result.stdout
    parts = sorted(p.name for p in out.glob("jax_cache.tar*"))
    assert parts == ["jax_cache.tar.part0", "jax_cache.tar.part1"]
    assert all((out / p).stat().st_size <= 15 * 2**20 for p in parts)
    carried = tmp_path / "carry"
    carried.mkdir()
    for p in parts:  # renamed as the docs say: jax_cache_<what>.tar.partN
        (carried / p.replace("jax_cache", "jax_cache_big")).write_bytes((out / p).read_bytes())
    next_cache = tmp_path / "cache2"
    unpacked = _dry_run(tmp_path / "out2", "scores_walker_run", JAX_COMPILATION_CACHE_DIR=str(next_cache),
                        CACHE_CARRY_DIR=str(carried))
    assert "unpacked 2 cache entries" in unpacked.stdout, unpacked.stdout + unpacked.stderr
    assert {p.name: p.read_bytes() for p in next_cache.iterdir()} == entries


_COMPILE_PROBE = """
import jax, jax.numpy as jnp
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
jax.jit(lambda x: jnp.sin(x @ x.T) * 2.0).lower(jnp.ones((8, 8))).compile()
"""


def _compile_probe(cache_dir):
    # the cache settings run_stages.sh exports (the script's line is checked below)
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(cache_dir), JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES="none",
               JAX_PLATFORMS="cpu")
    subprocess.run([sys.executable, "-c", _COMPILE_PROBE], env=env, check=True, timeout=120)


def test_a_carried_cache_hits_under_another_path(tmp_path):
    """The point of carrying the cache: entries written under one path are hits under another (no new entry is
    written), which needs jax's XLA caches off (their folder's path is part of every key)."""
    script = (ROOT / "scripts/gpu/run_stages.sh").read_text()
    assert "export JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES=${JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES:-none}" in script
    first, second = tmp_path / "machine1" / "runs" / "jax_cache", tmp_path / "machine2" / "repo" / "jax_cache"
    _compile_probe(first)
    written = sorted(p.name for p in first.iterdir())
    assert written
    out = tmp_path / "out"
    _dry_run(out, "pipe_e1", PACK_CACHE="1", JAX_COMPILATION_CACHE_DIR=str(first))
    carried = tmp_path / "carry"
    carried.mkdir()
    (carried / "jax_cache.tar").write_bytes((out / "jax_cache.tar").read_bytes())
    _dry_run(tmp_path / "out2", "pipe_e1", JAX_COMPILATION_CACHE_DIR=str(second), CACHE_CARRY_DIR=str(carried))
    _compile_probe(second)
    assert sorted(p.name for p in second.iterdir()) == written  # every compile a hit: nothing new written


def test_unknown_stage_of_an_earlier_call_does_not_fail_the_next(tmp_path):
    assert _dry_run(tmp_path, "nonsense").returncode == 2
    assert _dry_run(tmp_path, "scores_walker_run").returncode == 0  # same $OUT, as with a local default


def test_explain_cache_summarises_the_stage_log(tmp_path):
    """EXPLAIN_CACHE=1, run for real with a stand-in `python` that prints jax's cache log lines: the stage's summary
    lists its misses by module, its hits and its compiles over 1 s, and the tail shown leaves jax's lines out."""
    fake = tmp_path / "bin"
    fake.mkdir()
    (fake / "python").write_text("""#!/bin/sh
echo "explain=$JAX_EXPLAIN_CACHE_MISSES log=$JAX_LOG_COMPILES"
echo "WARNING:jax._src.compiler:PERSISTENT COMPILATION CACHE MISS for 'jit_finetune_train' with key 'k1'"
echo "WARNING:jax._src.compiler:Persistent compilation cache hit for 'jit_evaluate' with key 'k2'"
echo "WARNING:jax._src.dispatch:Finished XLA compilation of jit(finetune_train) in 63.2 sec"
echo "WARNING:jax._src.dispatch:Finished XLA compilation of jit(evaluate) in 0.5 sec"
echo "  never seen function:"
""")
    (fake / "python").chmod(0o755)
    out = tmp_path / "out"
    out.mkdir()
    env = dict(os.environ, OUT=str(out), EXPLAIN_CACHE="1", PATH=f"{fake}:{os.environ['PATH']}",
               JAX_COMPILATION_CACHE_DIR=str(tmp_path / "jax_cache"), CACHE_CARRY_DIR=str(tmp_path / "no_carry"))
    result = subprocess.run(["bash", "scripts/gpu/run_stages.sh", "scores_walker_run"], cwd=ROOT, env=env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = (out / "summary.txt").read_text()
    assert "scores_walker_run persistent-cache misses: jit_finetune_train x1, hits: 1" in summary
    assert "compile or cache load over 1 s: jit(finetune_train) 63.2 s" in summary
    assert "jit(evaluate)" not in summary  # 0.5 s: not over 1 s
    assert "explain=1 log=1" in result.stdout  # the stage ran with jax's logging on
    shown = result.stdout.split("=== scores_walker_run rc=")[0]
    assert "WARNING:jax" not in shown and "never seen function" not in shown  # kept out of the tail shown
    assert "CACHE MISS for 'jit_finetune_train'" in (out / "scores_walker_run.log").read_text()  # the log has all
