"""Shared command-line handling for scripts/: a preset, then tyro over PipelineConfig's fields."""
from __future__ import annotations

import argparse
import ast
import dataclasses
import importlib
import sys
import time
from typing import NoReturn

import tyro

from urlb_jax import config as config_lib

PRESETS = {"paper": config_lib.PipelineConfig, "smoke": config_lib.smoke,
           "paper-pixels": config_lib.paper_pixels, "smoke-pixels": config_lib.smoke_pixels,
           "urlb": config_lib.urlb, "urlb-pixels": config_lib.urlb_pixels}
PRESET_CHOICES = "{" + ",".join(PRESETS) + "}"


def _parse_hparam(text: str):
    if "=" not in text:
        raise SystemExit(f"--hparam expects key=value, got {text!r}")
    k, v = text.split("=", 1)
    try:
        return k, ast.literal_eval(v)
    except (ValueError, SyntaxError):
        return k, v


def _hparams_for_method(cfg: config_lib.PipelineConfig, default: config_lib.PipelineConfig):
    """A preset's method_hparams are for its own method (smoke-pixels: ICM's hidden_dim 32); with another --method
    and no --method-hparams, keep those the method accepts, so `--preset smoke-pixels --method none` runs."""
    from agents.base import method_hparam_names

    if cfg.method == default.method or cfg.method_hparams != default.method_hparams:
        return cfg
    try:
        valid = method_hparam_names(cfg.method)
    except KeyError:  # an unknown method is reported by make_method, with the valid names
        return cfg
    if valid is None:
        return cfg
    return dataclasses.replace(cfg, method_hparams=tuple(kv for kv in cfg.method_hparams if kv[0] in valid))


def _tasks_for_domain(cfg: config_lib.PipelineConfig, default: config_lib.PipelineConfig):
    """The smoke presets fine-tune walker's `stand`; with another --domain and no --finetune-tasks, that becomes
    the domain's first task when the domain has no `stand` (jaco), so `--preset smoke --domain jaco` runs."""
    domain_tasks = config_lib.DOMAINS.get(cfg.domain, ())  # an unknown domain is reported by validate()
    if domain_tasks and cfg.finetune_tasks == default.finetune_tasks and any(t not in domain_tasks for t in cfg.finetune_tasks):
        return dataclasses.replace(cfg, finetune_tasks=domain_tasks[:1])
    return cfg


TIME_LIMIT_EXIT_CODE = 3  # a run stopped by --time-limit-s: resumable, not failed


def deadline(args: argparse.Namespace) -> float | None:
    """--time-limit-s as a time.monotonic() instant, counted from now (the drivers' `deadline`)."""
    return None if args.time_limit_s is None else time.monotonic() + args.time_limit_s


def stopped_for_time(err: Exception) -> NoReturn:
    """A run.TimeLimitReached: say where it stopped and exit with TIME_LIMIT_EXIT_CODE."""
    print(err, file=sys.stderr)
    sys.exit(TIME_LIMIT_EXIT_CODE)


def parse(description: str, argv=None, **preset_overrides) -> tuple[config_lib.PipelineConfig, argparse.Namespace]:
    """`--preset NAME` (a key of PRESETS) picks the defaults; every PipelineConfig field is then a flag
    (e.g. --domain quadruped --num-seeds 10 --ddpg.batch-size 256); `--hparam k=v` overrides a method
    hyperparameter; `--out DIR` is the runs root."""
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", choices=sorted(PRESETS), default="paper")
    pre.add_argument("--out", default="runs")
    pre.add_argument("--hparam", action="append", default=[])
    pre.add_argument("--no-progress", action="store_true")
    pre.add_argument("--time-limit-s", type=float, default=None,
                     help="stop between chunks, with a checkpoint, before this many seconds pass (exit code 3)")
    pre.add_argument("--import", dest="imports", action="append", default=[],
                     help="import this module first (e.g. one that registers a new method)")
    known, rest = pre.parse_known_args(argv)
    for module in known.imports:
        importlib.import_module(module)
    default = PRESETS[known.preset](**preset_overrides)
    cfg = tyro.cli(config_lib.PipelineConfig, default=default, args=rest, description=description
                   + f"\n\nAlso: --preset {PRESET_CHOICES} (defaults), --out DIR, --hparam key=value, --import MODULE,"
                   " --no-progress, --time-limit-s SECONDS.")
    cfg = _hparams_for_method(_tasks_for_domain(cfg, default), default)
    if known.hparam:
        hp = dict(cfg.method_hparams)
        hp.update(_parse_hparam(h) for h in known.hparam)
        cfg = dataclasses.replace(cfg, method_hparams=tuple(sorted(hp.items())))
    return cfg, known
