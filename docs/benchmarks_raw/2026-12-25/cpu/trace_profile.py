"""Where tracing a pixel walker fine-tune's jitted `evaluate` and `finetune_train` goes: cProfile of
`jitted.trace` for the paper-pixels walker flip config at 1 seed, jax's in-memory caches cleared first as
urlb_jax.run.CompiledAlone does. A one-off measurement (BENCHMARKS.md, eighty-first session, 2026-12-25, this repo's
2-core CPU host, jax 0.10.2); from the repository root:
PYTHONPATH=. python docs/benchmarks_raw/2026-12-25/cpu/trace_profile.py evaluate
PYTHONPATH=. python docs/benchmarks_raw/2026-12-25/cpu/trace_profile.py finetune_train
(outputs: trace_profile_evaluate.txt and trace_profile_finetune_train.txt beside this file)
"""
import cProfile
import pstats
import sys
import time

from urlb_jax import xla_flags

xla_flags.set_defaults()  # before jax starts, as the scripts do
import jax  # noqa: E402

from urlb_jax import cli, run  # noqa: E402
from urlb_jax.pipeline import finetune_learners  # noqa: E402

which = sys.argv[1]  # evaluate | finetune_train
cfg, _ = cli.parse("trace profile", ["--preset", "paper-pixels", "--domain", "walker", "--method", "none",
                                     "--num-envs", "8", "--finetune-tasks", "flip", "--num-seeds", "1",
                                     "--out", "/tmp/trace_profile"])
fns = run.compiled(cfg)
seeds, task_ids, keys = finetune_learners(cfg, fns.pipe.task_ids, 0)
learners = jax.eval_shape(fns.init_scratch, task_ids, keys)  # shapes only: tracing needs no values
jax.clear_caches()
profile = cProfile.Profile()
start = time.time()
profile.enable()
if which == "evaluate":
    fns.evaluate.jitted.trace(learners, keys)
else:
    fns.finetune_train.jitted.trace(learners, jax.ShapeDtypeStruct((), "int32"))
profile.disable()
print(which, "trace s", time.time() - start)
pstats.Stats(profile).sort_stats("cumulative").print_stats(45)
