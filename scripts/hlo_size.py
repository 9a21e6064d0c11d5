"""Size of the pipeline's compiled functions as lowered StableHLO: a proxy for XLA compile time, measurable on CPU.

Lowering traces each function (no XLA compile): seconds on CPU, where jaco's GPU compiles take many minutes. The
op counts compare code changes (e.g. what a reset or a control step costs), not devices.

    python scripts/hlo_size.py --domain jaco            # the smoke preset's learner, one task
"""
from __future__ import annotations

import argparse
import collections
import re
import time

from urlb_jax import xla_flags

xla_flags.set_defaults()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from envs import elliptic_hessian  # noqa: E402
from urlb_jax import config, run  # noqa: E402
from urlb_jax.pipeline import finetune_learners  # noqa: E402


def op_counts(fn, *args) -> tuple[collections.Counter, float, int]:
    """(StableHLO op counts, seconds to lower, text size in bytes) of jit(fn) at these argument shapes."""
    t0 = time.perf_counter()
    text = jax.jit(fn).lower(*args).as_text()
    return collections.Counter(re.findall(r"stablehlo\.(\w+)", text)), time.perf_counter() - t0, len(text)


def scatter_results(text: str) -> collections.Counter:
    """{result type: count} of the StableHLO scatters in `text` (a scatter's type line follows its region). On the GPU
    a scatter can rewrite its whole operand, so a large result type repeated many times is a cost to look at
    (jaco's dense elliptic-cone Hessian: docs/ENVIRONMENTS.md)."""
    lines, found = text.splitlines(), collections.Counter()
    for i, line in enumerate(lines):
        if "stablehlo.scatter" not in line:
            continue
        j = i
        while j < len(lines) and not lines[j].lstrip().startswith("})"):
            j += 1
        types = re.findall(r"-> (tensor<[^>]*>)", lines[j] if j < len(lines) else "")
        found[types[-1] if types else "?"] += 1
    return found


def _elements(tensor_type: str) -> int:
    dims = [int(x) for x in re.findall(r"(\d+)x", tensor_type)]
    return int(np.prod(dims)) if dims else 1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--domain", default="jaco", choices=["walker", "quadruped", "jaco"])
    parser.add_argument("--scatters", type=int, default=0,
                        help="also list the env step's N largest scatter result types (count x elements)")
    parser.add_argument("--hessian", choices=elliptic_hessian.HESSIANS, default="blocks",
                        help="jaco's Newton Hessian: envs/elliptic_hessian.py's (default) or MJX's dense one")
    args = parser.parse_args()
    elliptic_hessian.use(args.hessian)
    task = {"walker": "run", "quadruped": "walk", "jaco": "reach_top_left"}[args.domain]
    cfg = config.smoke(domain=args.domain, finetune_tasks=(task,), method="none")
    fns = run.compiled(cfg)
    pipe = fns.pipe
    _, tasks, keys = finetune_learners(cfg, pipe.task_ids, 0)
    ls = jax.eval_shape(fns.init_scratch, tasks, keys)  # [learners, ...] shapes
    batch = ls.env.obs.shape[:2]  # [learners, envs]
    action = jax.ShapeDtypeStruct(batch + (pipe.env.action_size,), jnp.float32)
    env_keys = jax.ShapeDtypeStruct(batch + (2,), jnp.uint32)
    env_tasks = jax.ShapeDtypeStruct(batch, jnp.int32)
    functions = {
        "env step": (jax.vmap(jax.vmap(pipe._env_step)), ls.env, action),
        "env reset": (jax.vmap(jax.vmap(pipe._env_reset)), env_keys, env_tasks),
        "evaluate": (jax.vmap(pipe.evaluate), ls, keys),
        "fine-tune training block": (jax.vmap(pipe.finetune_train, in_axes=(0, None)), ls, jnp.int32(0)),
    }
    print(f"| {args.domain} (smoke preset, {batch[0]} learners x {batch[1]} envs, {args.hessian} Hessian) | StableHLO ops | text MB "
          f"| lowered in s |\n|---|---|---|---|")
    for name, (fn, *fn_args) in functions.items():
        ops, seconds, size = op_counts(fn, *fn_args)
        print(f"| {name} | {sum(ops.values()):,} | {size / 1e6:.2f} | {seconds:.1f} |", flush=True)
    if args.scatters:
        fn, *fn_args = functions["env step"]
        found = scatter_results(jax.jit(fn).lower(*fn_args).as_text())
        print(f"\nenv step: {sum(found.values())} scatters, {sum(_elements(t) * n for t, n in found.items()):,} result "
              "elements in all\n| scatter result | count | elements each |\n|---|---|---|")
        for t, n in sorted(found.items(), key=lambda kv: -_elements(kv[0]) * kv[1])[:args.scatters]:
            print(f"| `{t}` | {n} | {_elements(t):,} |")


if __name__ == "__main__":
    main()
