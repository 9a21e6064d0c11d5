"""The scripts' command line (urlb_jax.cli): flags, presets, method hyperparameters and the help text."""
import re

import pytest

from urlb_jax import cli


def _help(capsys) -> str:
    with pytest.raises(SystemExit):
        cli.parse("test", ["--help"])
    return re.sub(r"\s+", " ", re.sub(r"[│╭╮╰╯─]", " ", capsys.readouterr().out))


def test_each_ddpg_flag_has_its_own_help(capsys):
    # A comment above one dataclass field once became the help of every field after it (tyro's comment rule).
    text = _help(capsys)
    schedule_help = "'linear(a,b,T)'"
    assert schedule_help in text.split("--ddpg.stddev-schedule", 1)[1].split("--ddpg.stddev-clip", 1)[0]
    assert schedule_help not in text.split("--ddpg.stddev-clip", 1)[1]


def test_flags_preset_and_hparams():
    cfg, known = cli.parse("test", ["--preset", "smoke", "--domain", "quadruped", "--ddpg.batch-size", "64",
                                    "--hparam", "icm_scale=2.5", "--out", "/tmp/x"])
    assert (cfg.domain, cfg.ddpg.batch_size, known.out, known.preset) == ("quadruped", 64, "/tmp/x", "smoke")
    assert dict(cfg.method_hparams)["icm_scale"] == 2.5


def test_bad_hparam_is_a_clear_error():
    with pytest.raises(SystemExit, match="key=value"):
        cli.parse("test", ["--hparam", "no_equals_sign"])


def test_smoke_preset_with_jaco_fine_tunes_a_jaco_task():
    from urlb_jax import cli

    cfg, _ = cli.parse("test", ["--preset", "smoke", "--domain", "jaco"])
    assert cfg.finetune_tasks == ("reach_top_left",)
    cfg, _ = cli.parse("test", ["--preset", "smoke", "--domain", "quadruped"])
    assert cfg.finetune_tasks == ("stand",)  # quadruped has a stand task: kept
    cfg, _ = cli.parse("test", ["--preset", "smoke", "--domain", "jaco", "--finetune-tasks", "reach_top_right"])
    assert cfg.finetune_tasks == ("reach_top_right",)


def test_time_limit_flag_gives_a_deadline_and_exit_code_3(capsys):
    import time

    from urlb_jax import run

    _, args = cli.parse("test", ["--preset", "smoke", "--time-limit-s", "60"])
    assert 59 < cli.deadline(args) - time.monotonic() <= 60
    _, args = cli.parse("test", ["--preset", "smoke"])
    assert cli.deadline(args) is None
    with pytest.raises(SystemExit) as stop:
        cli.stopped_for_time(run.TimeLimitReached("pre-training", 2000))
    assert stop.value.code == cli.TIME_LIMIT_EXIT_CODE == 3
    assert "stopped at 2000 frames" in capsys.readouterr().err


def test_urlb_presets_are_the_paper_presets_at_one_env_per_seed(capsys):
    """--preset urlb / urlb-pixels: URLB's single stream per seed (E = 1, finished episodes only), every other
    default the paper preset's; flags still override them; an unknown preset names the valid ones."""
    import dataclasses

    from urlb_jax import config

    cfg, _ = cli.parse("test", ["--preset", "urlb", "--domain", "quadruped"])
    paper, _ = cli.parse("test", ["--domain", "quadruped"])
    assert (cfg.num_envs, cfg.samples_running_episodes) == (1, False)
    assert (paper.num_envs, paper.samples_running_episodes) == (16, True)
    assert dataclasses.replace(cfg, num_envs=paper.num_envs) == paper
    pixels, _ = cli.parse("test", ["--preset", "urlb-pixels"])
    assert pixels == config.paper_pixels(num_envs=1) and pixels.action_repeat == 2
    cfg, _ = cli.parse("test", ["--preset", "urlb", "--num-envs", "4"])
    assert cfg.num_envs == 4
    with pytest.raises(SystemExit):
        cli.parse("test", ["--preset", "urlbx"])
    assert "urlb-pixels" in capsys.readouterr().err
    assert "urlb-pixels" in _help(capsys)


def test_smoke_pixels_preset_with_another_method_keeps_the_hparams_it_accepts():
    # the preset's small nets are ICM's hidden_dim 32: from-scratch DDPG and ProtoRL take no hidden_dim
    def hparams(*argv):
        return dict(cli.parse("test", ["--preset", "smoke-pixels", *argv])[0].method_hparams)

    assert hparams() == {"hidden_dim": 32} == hparams("--method", "rnd")
    assert hparams("--method", "none") == {} == hparams("--method", "proto")
    assert hparams("--method", "proto", "--hparam", "pred_dim=16") == {"pred_dim": 16}
