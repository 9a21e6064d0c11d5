#!/usr/bin/env bash
# Runs benchmark stages on the GPU machine, each under its own time limit, logging to $OUT.
#   bash scripts/gpu/run_stages.sh STAGE...      (stages are defined below; the tables print last)
# Each stage's full log is $OUT/<stage>.log and its markdown table $OUT/<stage>.md.
#   DRY_RUN=1 bash scripts/gpu/run_stages.sh STAGE...   prints each stage's command instead of running it (no GPU
#   needed; tests/test_gpu_stages.py checks the stage names' flags parse): check a stage name before a device call.
#   PACK_CACHE=1 bash scripts/gpu/run_stages.sh STAGE   also returns the compile cache for the next machine (below).
set -u
OUT=${OUT:-/tmp/out}; mkdir -p "$OUT"; rm -f "$OUT/unknown_stages.txt"
# In a dry run `timeout LIMIT CMD...` prints CMD (one line, "DRY_RUN:" first) and runs nothing.
if [ -n "${DRY_RUN:-}" ]; then timeout() { while [[ $1 == --* ]]; do shift; done; echo "DRY_RUN: ${*:2}"; }; fi
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
# Compiled executables persist in runs/ (git-ignored, kept between calls while the machine stays warm): a stage
# cut by its limit and sent again skips the compiles that finished (jaco's take ~430 s each on the H200).
export JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$PWD/runs/jax_cache}
# The cache can also outlive the machine: PACK_CACHE=1 packs its new entries into $OUT/jax_cache.tar at the end
# (PACK_CACHE_MAX_MIB, default 15: one file that comes back through $OUT; over 15.5 MiB the tar is split into
# jax_cache.tar.part0, .part1, ... of 15 MiB, each a file of its own); put the file(s) in .jax_cache_carry/
# (git-ignored) here under a name of their own (jax_cache_<what>.tar[.partN]) and name the folder in the next call's
# carry ([".whl", ".jax_cache_carry"]), and this script unpacks them all first, so that a fresh machine skips the
# compiles earlier ones did. Entries unpacked from the carry are not packed again (they are here already). Entries
# are keyed by the GPU model and jaxlib (an H100's do not serve an H200): a miss only recompiles. $OUT returns at
# most 8 files of 16 MiB: a score stage writes 5 (log, 3 CSVs, summary), so pack with one such stage per call. The
# carried tree stays under 64 MiB: wheels 27 MB + checkout ~8 MB leave ~29 MiB for all the carried tars.
# First packed on the GPU in the fifty-ninth session (jaco, H100: 2 entries, 8.9 MiB); unpacking not yet used there.
# By default jax puts XLA's per-fusion autotune cache in a folder of the cache dir and that folder's path enters
# every entry's key, so a cache unpacked under another path would never hit (seen on CPU, jax 0.10.2); without
# it the key is path-free (the autotune results are inside each cached executable anyway).
export JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES=${JAX_PERSISTENT_CACHE_ENABLE_XLA_CACHES:-none}
CACHE_CARRY_DIR=${CACHE_CARRY_DIR:-$PWD/.jax_cache_carry}
mkdir -p "$JAX_COMPILATION_CACHE_DIR"
carried_tar() { if [[ $1 == *.part0 ]]; then cat "${1%0}"[0-9]; else cat "$1"; fi; }  # a tar or its parts, in order
CARRIED=()  # the entries unpacked from the carry
for f in "$CACHE_CARRY_DIR"/jax_cache*.tar "$CACHE_CARRY_DIR"/jax_cache*.tar.part0; do
  [ -f "$f" ] || continue
  mapfile -t names < <(carried_tar "$f" | tar -t | grep -v '/$')
  carried_tar "$f" | tar -x -C "$JAX_COMPILATION_CACHE_DIR" && CARRIED+=("${names[@]}") \
    && echo "unpacked ${#names[@]} cache entries from $f"
done
# The card, its driver and the PJRT platform version, into the summary: a cache entry's key holds the device kind and
# the platform version, so a carried tar that misses on a card of its own model can be told apart by these. (The
# seventy-seventh session's 1-seed H100 tar missed on the eighty-second session's H100, cause not found.)
if [ -z "${DRY_RUN:-}" ] && command -v nvidia-smi > /dev/null; then
  card=$(nvidia-smi --query-gpu=name,driver_version --format=csv,noheader | head -1)
  pjrt=$(python3 -c 'import jax.extend as e; b = e.backend.get_backend(); print(b.platform, b.platform_version)' 2>&1)
  echo "device: $card, ${pjrt##*$'\n'}" | tee -a "$OUT/summary.txt"
fi
was_carried() { local c; for c in "${CARRIED[@]}"; do [ "$c" == "$1" ] && return 0; done; return 1; }
pack_cache() {  # the new entries of the compile cache into $OUT/jax_cache.tar (jax stores them compressed already,
  # so the tar is not): the largest first (the longest compiles, as a rule) while they fit PACK_CACHE_MAX_MIB
  local max=$(( ${PACK_CACHE_MAX_MIB:-15} * 1024 * 1024 )) total=0 new=0 size name kept=() left=()
  while read -r size name; do
    was_carried "$name" && continue
    new=$((new + 1))
    if [ $((total + size)) -le "$max" ]; then kept+=("$name"); total=$((total + size))
    else left+=("$name ($((size / 1024)) KiB)"); fi
  done < <(cd "$JAX_COMPILATION_CACHE_DIR" && find . -maxdepth 1 -type f -printf '%s %P\n' | sort -rn)
  echo "jax cache: ${#kept[@]} of $new new entries kept, $((total / 1024)) KiB (at most ${PACK_CACHE_MAX_MIB:-15}" \
    "MiB; ${#CARRIED[@]} carried in, not packed again)"
  [ ${#left[@]} -eq 0 ] || echo "jax cache: left out: ${left[*]}"
  [ ${#kept[@]} -eq 0 ] && return 0
  tar -cf "$OUT/jax_cache.tar" -C "$JAX_COMPILATION_CACHE_DIR" "${kept[@]}"
  if [ "$(stat -c %s "$OUT/jax_cache.tar")" -gt $((31 * 512 * 1024)) ]; then  # over 15.5 MiB: split
    split -b 15M -d -a 1 "$OUT/jax_cache.tar" "$OUT/jax_cache.tar.part" && rm "$OUT/jax_cache.tar"
    echo "jax cache: split into $(find "$OUT" -maxdepth 1 -name 'jax_cache.tar.part*' | wc -l) parts of at most 15 MiB"
  fi
}
# A device call may run 600 s at most: each stage's limit is cut to what is left of CALL_BUDGET_S, so that
# several stages can share one call (the last one gets the remainder; benchmark tables are saved row by row).
# (timeout's own kill-after, 10 s, and the wheel install come on top; a stage with nothing left gets 1 s.) So keep
# CALL_BUDGET_S <= 575 for a 600 s call. 2026-12-22 (fifty-ninth session) a jaco stage compiling at its limit did not
# stop on SIGINT (560 s limit, killed at 591 s, rc 137); the next, at CALL_BUDGET_S=575 with the kill-after then 30 s,
# ran past the call's 600 s and came back cut. SIGINT saves nothing a kill loses (the scripts do not catch it: the
# chunk in flight is lost either way, the last checkpoint stands). `stdbuf -oL tr` below: a plain tr held the log
# in its buffer, and the cut call's log came back empty.
CALL_BUDGET_S=${CALL_BUDGET_S:-555}
[ "$CALL_BUDGET_S" -le 575 ] || echo "warning: CALL_BUDGET_S=$CALL_BUDGET_S leaves under 25 s of a 600 s call for" \
  "the 10 s kill-after and the wheel install"
# XLA:GPU command buffers incl. WHILE / CONDITIONAL (CUDA graph conditional nodes): envs_cmdbuf, pipe_e1_cmdbuf
CMDBUF_FLAGS=--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL
budget() { local left=$((CALL_BUDGET_S - SECONDS)); [ "$left" -lt 1 ] && left=1; [ "$1" -lt "$left" ] && echo "$1" || echo "$left"; }
stage() {  # name, seconds, command...
  local name=$1 limit=$(budget "$2"); shift 2
  echo "=== $name (limit ${limit}s): $*" | tee -a "$OUT/summary.txt"
  local t0=$SECONDS
  timeout --signal=INT --kill-after=10 "$limit" "$@" --out "$OUT/$name.md" 2>&1 | tee "$OUT/$name.log"
  echo "=== $name rc=${PIPESTATUS[0]} wall=$((SECONDS - t0))s" | tee -a "$OUT/summary.txt"
}
flag_halves() {  # name, seconds off, seconds on, XLA flags, command...: the command without, then with the flags
  # (no compilation cache, so that each half compiles)
  local name=$1 off=$2 on=$3 flags=$4; shift 4
  stage "${name}_off" "$off" env XLA_FLAGS= JAX_ENABLE_COMPILATION_CACHE=false "$@"
  stage "${name}_on" "$on" env XLA_FLAGS="$flags" JAX_ENABLE_COMPILATION_CACHE=false "$@"
}
cmdbuf_halves() { local name=$1 off=$2 on=$3; shift 3; flag_halves "$name" "$off" "$on" "$CMDBUF_FLAGS" "$@"; }
# The E=1 walker pipeline (10 seeds, one env each) timed after the 4,000 seed frames: pipe_e1, pipe_e1_cmdbuf
PIPE_E1=(python scripts/benchmark_pipeline.py --domain walker --methods none --seeds 10 --num-envs 1
  --replay-capacity 100000 --untimed-chunks 3 --timed-chunks 1 --compile-workers 1)
# EXPLAIN_CACHE=1: jax logs each persistent-cache miss and hit, and each compile (a cache load included) with its
# time, into the stage's log; the resumable stages then summarise them (a resume whose cache works misses none, and
# its loads are short), and the warnings stay out of the tail shown (jax's logger lines and indented ones; the log
# in $OUT keeps all).
TAIL_DROP="it/s\|frame/s"
[ -z "${EXPLAIN_CACHE:-}" ] || { export JAX_EXPLAIN_CACHE_MISSES=1 JAX_LOG_COMPILES=1
  TAIL_DROP="$TAIL_DROP\|^WARNING:jax\._src\|^  "; }
cache_report() {  # run name: its log's persistent-cache misses by module, its hits, and its compiles over 1 s
  [ -n "${EXPLAIN_CACHE:-}" ] || return 0
  local log="$OUT/$1.log"
  { echo "--- $1 persistent-cache misses: $(grep -o "CACHE MISS for '[^']*'" "$log" | cut -d"'" -f2 | sort | uniq -c \
      | sort -rn | awk '{printf "%s x%s, ", $2, $1}')hits: $(grep -c "Persistent compilation cache hit" "$log")"
    grep -o "Finished XLA compilation of .* in [0-9.]* sec" "$log" | awk '$(NF-1) > 1 {
      printf "    compile or cache load over 1 s: %s %.1f s\n", $5, $(NF-1)}'; } | tee -a "$OUT/summary.txt"
}
flat_csvs() {  # run name: its CSVs and configs into $OUT, flat (nested folders do not come back from the device)
  [ -d "runs/$1" ] || return 0
  (cd "runs/$1" && find . -name "*.csv" -o -name "config.json" | while read -r f; do
    cp "$f" "$OUT/$1__$(echo "${f#./}" | tr / _)"; done)
}
finetune_from_scratch() {  # name, domain, envs per seed, seconds, finetune.py flags...: from scratch, 100k frames
  # (the flags name the seeds, tasks and replay; all learners vmapped). The run lives in runs/ (git-ignored, kept
  # between calls while the machine stays warm) and checkpoints where it stops for the limit, so a run cut by the
  # limit resumes when the same stage is sent again on the warm machine. Its CSVs are copied to $OUT. The period
  # (10 chunks of 10k frames: the end) adds no other save than each call's first, which times a save for the stop
  # verdict (urlb_jax/run.py _end_chunk): a save every chunk cost ~5 s of one pixel seed's 33 s chunk and ~8.5 s of
  # a 3-seed batch's 90 s (2026-12-24, H200), and more saves would only shorten what a backstop kill loses (runs/
  # is lost with the machine anyway). Until 2026-12-24 (sixty-seventh session) the period was 1.
  # --time-limit-s stops it between chunks, at a checkpoint, before the limit (rc=3: resumable); the timeout
  # stays as the backstop (2026-12-16, tenth session: SIGINT could not stop a 110 s chunk, rc=137, the
  # chunk in flight lost).
  local name=$1 domain=$2 envs=$3 limit=$(budget "$4"); shift 4
  echo "=== $name (limit ${limit}s; resumes if runs/$name has a checkpoint)" | tee -a "$OUT/summary.txt"
  local t0=$SECONDS
  timeout --signal=INT --kill-after=10 "$limit" python scripts/finetune.py --domain "$domain" --method none \
    --snapshot 0 --num-envs "$envs" --checkpoint-every-chunks 10 --time-limit-s $((limit - 15)) \
    "$@" --out "runs/$name" 2>&1 | stdbuf -oL tr '\r' '\n' | tee "$OUT/$name.log" | grep -v "$TAIL_DROP" | tail -45
  echo "=== $name rc=${PIPESTATUS[0]} wall=$((SECONDS - t0))s" | tee -a "$OUT/summary.txt"
  cache_report "$name"
  flat_csvs "$name"
}
# From-scratch stages: scores_* is E=16 under today's default, urlb16_* E=16 under URLB's finished-episodes-only
# replay rule (the default before 2026-12-16, ninth session), e1_* URLB's one env per seed. E=1 is latency-bound
# (quadruped ~4 ms, walker ~8.5 ms per control step), so its 100k frames take more than one call: send it again.
# 2026-12-22 (H100, fifty-seventh session): e1_walker_run 157-159 s per 10k-frame chunk, so 100k from 0 is 4 calls.
pre() {  # name, domain, method, seconds, first seed, seeds: 500k-frame pre-training, then fine-tuning its 500k
  # snapshot on the domain's 4 tasks; resumable across calls on the warm machine like the e1_* stages (runs/ is kept
  # while it stays warm).
  local name=$1 domain=$2 method=$3 limit=$(budget "$4") seed=$5 seeds=$6
  echo "=== $name (limit ${limit}s; resumes if runs/$name has checkpoints)" | tee -a "$OUT/summary.txt"
  local t0=$SECONDS
  # A 500k capacity holds all 500k frames, so sampling is URLB's 1M buffer's (fine-tuning starts a new replay).
  timeout --signal=INT --kill-after=10 "$limit" python scripts/pretrain.py --then-finetune --domain "$domain" \
    --method "$method" --seed "$seed" --num-seeds "$seeds" --pretrain-frames 500000 --snapshots 100000 500000 \
    --finetune-snapshots 500000 --replay-capacity 500000 --checkpoint-every-chunks 1 \
    --time-limit-s $((limit - 15)) --out "runs/$name" 2>&1 \
    | stdbuf -oL tr '\r' '\n' | tee "$OUT/$name.log" | grep -v "$TAIL_DROP" | tail -45
  echo "=== $name rc=${PIPESTATUS[0]} wall=$((SECONDS - t0))s" | tee -a "$OUT/summary.txt"
  cache_report "$name"
  flat_csvs "$name"
}
stage_tasks() {  # the task part of a stage name -> task names: walk_run -> "walk run"; jaco's keep their
  # underscores: reach_top_left_reach_bottom_right -> "reach_top_left reach_bottom_right"
  sed -E 's/reach_(top|bottom)_(left|right)/reach-\1-\2/g' <<< "$1" | tr _ ' ' | tr - _
}
seed_group() {  # stage name without its prefix -> "rest first_seed seeds"; a _<seed>x<n> suffix picks seeds
  # seed..seed+n-1, none means all 10 (seed i is the same learner in any batch, so groups add up to a 10-seed run)
  if [[ $1 =~ ^(.+)_([0-9]+)x([0-9]+)$ ]]; then echo "${BASH_REMATCH[1]} ${BASH_REMATCH[2]} ${BASH_REMATCH[3]}"
  else echo "$1 1 10"; fi
}
pixel_from_scratch() {  # stage name, envs per seed, conv impl, "<domain>_<task>[_<seed>x<n>]": DrQ-v2 from scratch
  local name=$1 envs=$2 conv=$3 rest seed seeds; read -r rest seed seeds <<< "$(seed_group "$4")"
  finetune_from_scratch "$name" "${rest%%_*}" "$envs" 570 --preset paper-pixels --finetune-tasks "${rest#*_}" \
    --seed "$seed" --num-seeds "$seeds" --ddpg.conv-impl "$conv"
}
run_one() {  # one stage by name
  local s=$1
  case $s in
    # Each stage compiles all its configurations first, W at a time (threads), then times them one by one.
    # 2026-12-15 (H100), one compile at a time: 16-25 s per batch size; walker 19-67 ms per step.
    # 2026-12-15 (H200), quadruped dmc + fast, 8 at a time: 181 s to compile all, 213 s for the call (docs/BENCHMARKS.md).
    envs_walker) stage envs_walker 160 python scripts/benchmark_envs.py --domains walker --settings dmc fast --only 10/20 --batch-sizes 1 16 256 4096 --steps 20 --repeats 2 --compile-workers 12 ;;
    # 2026-12-21: today's fast (every body geom vs floor) beside the old one (toes + torso: "4/4, pruned").
    envs_quadruped_floor) stage envs_quadruped_floor 330 python scripts/benchmark_envs.py --domains quadruped --settings fast --only "4/4, pruned" --batch-sizes 1 16 256 4096 --steps 20 --repeats 2 --compile-workers 8 ;;
    # Small batches are latency-bound. MJX's Newton solver and line search are while loops (several per substep),
    # and without command buffers XLA:GPU decides each iteration on the host; command buffers of type WHILE and
    # CONDITIONAL (CUDA graph conditional nodes, openxla/xla issue 6973) were to keep those loops on the device.
    # The same B = 1 and 16 rows without and with them (fifty-third session). Measured in the fifty-fifth (H100,
    # walker B = 1 and 10, quadruped B = 1): 6-10% slower with them, not faster. A jaxlib that rejects the flag
    # fails the second half alone. ~340 s, an estimate; no compilation cache (its key may not see XLA_FLAGS).
    # The off half takes at most half of what is left of the call, so that a short call times both.
    envs_cmdbuf) local half=$(( (CALL_BUDGET_S - SECONDS) / 2 ))
        cmdbuf_halves envs_cmdbuf $(( half < 170 ? half : 170 )) 170 python scripts/benchmark_envs.py \
          --domains quadruped --settings fast --batch-sizes 1 16 --steps 20 --repeats 3 --compile-workers 2 ;;
    # envs_cmdbuf for a call of ~250 s (a session that starts with ~360 s of device time; fifty-fifth session):
    # walker, the e1_* runs' next domain, at B = 1 and 10 (10 seeds of one env each), each half half of the call.
    envs_cmdbuf_walker) cmdbuf_halves envs_cmdbuf_walker $(( (CALL_BUDGET_S - SECONDS) / 2 )) 170 \
          python scripts/benchmark_envs.py --domains walker --settings fast --batch-sizes 1 10 --steps 20 --repeats 3 \
          --compile-workers 2 ;;
    # The same idea on the whole E=1 loop (URLB's one env per seed: walker, 10 seeds, one 1,000-frame episode per
    # chunk, 500 updates per seed in each steady chunk), whose chunk time bounds the e1_* stages. ~380 s, an estimate
    # (2026-12-20, H200: the E=4 walker pipeline compiled in ~120 s).
    # pipe_e1: its off half alone (~210 s), since command buffers did not cut the B = 1 step (fifty-fifth session).
    pipe_e1) stage pipe_e1 210 "${PIPE_E1[@]}" ;;
    pipe_e1_cmdbuf) cmdbuf_halves pipe_e1_cmdbuf 210 210 "${PIPE_E1[@]}" ;;
    envs_quadruped) stage envs_quadruped 330 python scripts/benchmark_envs.py --domains quadruped --settings dmc fast --only "4/8, pruned" --batch-sizes 1 16 256 4096 --steps 20 --repeats 2 --compile-workers 12 ;;
    # 2026-12-15 (H200), jaco fast, 4 at a time: 491 s to compile; 46.4 ms/step at B=1, 129 ms at B=16 (so ~33 s at
    # B=4096, an extrapolation: hence 3 steps, 1 repeat). If the limit cuts it, send it again on the warm machine:
    # the compiles come from the cache. envs_jaco_pairs times the old fast (all robot-Duplo pairs) beside today's.
    envs_jaco) stage envs_jaco 570 python scripts/benchmark_envs.py --domains jaco --settings fast --batch-sizes 1 16 256 4096 --steps 3 --repeats 1 --compile-workers 4 ;;
    envs_jaco_pairs) stage envs_jaco_pairs 570 python scripts/benchmark_envs.py --domains jaco --settings fast --only "all robot" --batch-sizes 1 16 --steps 5 --repeats 2 --compile-workers 4 ;;
    # Is jaco's ~430 s GPU compile XLA's GEMM autotuning? One B=16 compile with autotuning off, beside envs_jaco's
    # B=16 row (on CPU the analogous deep-chain blow-up was the fusion emitters: ../shared/MJX.md).
    # (envs_jaco_llvm_parallel, fifty-ninth session, is gone: the device's jaxlib 0.11.2 rejects
    # --xla_gpu_enable_llvm_module_compilation_parallelism, "Unknown flag in XLA_FLAGS", sixtieth session.)
    # Jaco's step on the GPU grew with the batch (H100, sixtieth session: 83 ms at B = 16, 776 ms at B = 160),
    # its profile's top kernels, by inference, MJX's dense elliptic-cone Hessian (scripts/profile_env_step.py).
    # envs_jaco_hessian times envs/elliptic_hessian.py's block Hessian (the envs default) against MJX's dense one at the fine-tune's
    # batch (10 learners x 16 envs) and B = 16, two compiles at a time per variant (2026-12-23, H100: 259 s; B = 160
    # 54.9 against 771.1 ms). profile_jaco: the kernels of the default's step at both batches (~170 s).
    envs_jaco_hessian) stage envs_jaco_hessian 570 python scripts/benchmark_envs.py --domains jaco --settings fast --batch-sizes 16 160 --steps 3 --repeats 2 --hessian both --compile-workers 2 ;;
    profile_jaco) stage profile_jaco 300 python scripts/profile_env_step.py --domain jaco --batch-sizes 16 160 --steps 3 --repeats 1 --top 30 ;;
    envs_jaco_autotune0) XLA_FLAGS="${XLA_FLAGS:-} --xla_gpu_autotune_level=0" stage envs_jaco_autotune0 570 python scripts/benchmark_envs.py --domains jaco --settings fast --batch-sizes 16 --steps 3 --repeats 2 ;;
    # Does a resume in a new process load its compiled functions from the persistent cache (sixty-second session:
    # the GPU's jaco resumes spent ~2 min more in their first chunk than a steady one; the CPU's wrote no entry)?
    resume_cache_check) stage resume_cache_check 300 python scripts/gpu/resume_cache_check.py --workdir "$OUT/rcc" ;;
    render) stage render 150 python scripts/benchmark_render.py ;;
    # jaco alone at the three batch sizes (2026-12-16, H200: the 150 s render stage was cut at jaco B=1024).
    render_jaco) stage render_jaco 240 python scripts/benchmark_render.py --domains jaco --batches 1 64 1024 ;;
    # A 10-seed walker chunk (16k frames per seed, 8k updates) is ~35 s (estimate: 1,000 B=160 steps + 8k vmapped
    # updates); with init and the first chunk, ~50 s per method after the compiles, so the methods take two calls.
    pipe_methods_a) stage pipe_methods_a 560 python scripts/benchmark_pipeline.py --domain walker --methods none icm disagreement rnd apt --seeds 10 --compile-workers 5 ;;
    pipe_methods_b) stage pipe_methods_b 560 python scripts/benchmark_pipeline.py --domain walker --methods proto smm diayn aps --seeds 10 --compile-workers 4 ;;
    # 100 seeds alone (1 and 10 ran in the seventeenth session, H200): ~80 s compile, then init and two chunks of
    # ~8k vmapped updates each at 100 seeds (an estimate: ~150 s + ~200 s), so it needs the whole call.
    pipe_seeds100) stage pipe_seeds100 570 python scripts/benchmark_pipeline.py --domain walker --methods none --seeds 100 --replay-capacity 200000 --timed-chunks 1 --compile-workers 1 ;;
    # The same at E=4, beside 10 seeds at E=4 so that the seed scaling compares like for like (E=16's 10-seed row is
    # above): a chunk is 4,000 frames and 2,000 updates per seed, the first chunk all seed frames (no updates since
    # c1e6813), so ~80 s of compiles (two at once), init, then two ~1-min chunks at 100 seeds (an estimate). The
    # update-to-data ratio is E=16's; only the stepping latency's share differs.
    # 100 seeds is timed first (rows are saved as they finish), so a call cut short still keeps the row it is for.
    pipe_seeds100_e4) stage pipe_seeds100_e4 450 python scripts/benchmark_pipeline.py --domain walker --methods none --seeds 100 10 --num-envs 4 --replay-capacity 200000 --timed-chunks 1 --compile-workers 2 ;;
    pipe_seeds) stage pipe_seeds 560 python scripts/benchmark_pipeline.py --domain walker --methods none --seeds 1 100 --replay-capacity 200000 --timed-chunks 1 --compile-workers 2 ;;
    # Pixels are update-bound (2026-12-16, H100: 89.5 ms per 10-seed DrQ-v2 step, so ~360 s per E=16 chunk).
    # E=8 (the paper-pixels preset) halves the chunk: 8,000 frames and 2,000 updates per seed.
    # 10 seeds alone (issue 5's row), for a call with less time: compile, init, first chunk, one timed chunk.
    pipe_pixels10) stage pipe_pixels10 560 python scripts/benchmark_pipeline.py --domain walker --obs-type pixels --methods none --seeds 10 --num-envs 8 --batch-size 256 --replay-capacity 20000 --timed-chunks 1 --compile-workers 1 ;;
    # E=4 for a call with ~300 s: 4,000 frames per seed per chunk, the first chunk all seed frames (no updates),
    # one timed chunk of 1,000 updates per seed; the same update-to-data ratio as E=8.
    pipe_pixels10_e4) stage pipe_pixels10_e4 300 python scripts/benchmark_pipeline.py --domain walker --obs-type pixels --methods none --seeds 10 --num-envs 4 --batch-size 256 --replay-capacity 20000 --timed-chunks 1 --compile-workers 1 ;;
    # The same configuration's first chunk alone (all seed frames, so no updates since the gate fix c1e6813), for a
    # call with ~200 s left: on the old gate it took as long as a steady chunk (83.7 s vs 80.1 s, 2026-12-19, H200).
    pipe_pixels10_first) stage pipe_pixels10_first 190 python scripts/benchmark_pipeline.py --domain walker --obs-type pixels --methods none --seeds 10 --num-envs 4 --batch-size 256 --replay-capacity 20000 --timed-chunks 0 --compile-workers 1 ;;
    # URLB's one env per seed from pixels, 5 seeds (the pixe1_ stage's program, to size it): chunks of one 1,000-frame
    # episode, the first 4 all seed frames, then 2 timed chunks of 250 updates per seed; for a call with ~200 s.
    pipe_pixels5_e1) stage pipe_pixels5_e1 180 python scripts/benchmark_pipeline.py --domain walker --obs-type pixels --methods none --seeds 5 --num-envs 1 --batch-size 256 --replay-capacity 20000 --untimed-chunks 3 --timed-chunks 2 --conv-impl lax_map --compile-workers 1 ;;
    pipe_pixels) stage pipe_pixels 560 python scripts/benchmark_pipeline.py --domain walker --obs-type pixels --methods none --seeds 1 10 --num-envs 8 --batch-size 256 --replay-capacity 20000 --compile-workers 2 ;;
    # The DrQ-v2 step at 3 and 5 seeds (float32, the pipeline's default), to size pix_* seed groups: 25,000 updates
    # per seed in a 100k-frame run, so a group fits one session where 25,000 x its step time is well under ~1,500 s.
    pixel_update_groups) stage pixel_update_groups 150 python scripts/benchmark_pixel_update.py --methods none --seeds 3 5 --conv-impl lax --steps 20 --repeats 2 ;;
    # The pixel gradient step alone: do bfloat16 convs help the encoder? and ICM's cost beside DrQ-v2's.
    pixel_update) stage pixel_update 400 python scripts/benchmark_pixel_update.py --methods none icm --seeds 1 10 --conv-impl lax --conv-dtype float32 bfloat16 --steps 20 --repeats 2 ;;
    # Seventy-fifth session: pixel_update gave 3.79 ms for one seed's step, 81.8 ms for 10 vmapped (lax: a grouped
    # conv), bfloat16 no faster, and pixel ICM at 10 seeds out of memory (the benchmark did not yet donate). This
    # times conv_impl lax_map (one ungrouped conv per seed) against lax, and ICM at 10 seeds with donation.
    pixel_update_map) stage pixel_update_map 300 python scripts/benchmark_pixel_update.py --methods none icm --seeds 1 10 --conv-impl lax lax_map --steps 20 --repeats 2 ;;
    # scores_<domain> runs the 4 tasks at once (40 learners); scores_<domain>_<task> one task (10 learners).
    # Jaco's task names keep their underscores (stage_tasks): scores_jaco_reach_top_left. One jaco task, sized from
    # its parts (an estimate, MJX 4.1.0 step times, H100): 6,250 control steps at B = 160 (85-107 ms at B = 16-256)
    # ~625 s, 11 evaluations of 250 steps at B = 100 ~250 s, 50k updates per learner ~200-250 s, compiles ~300-700 s
    # (envs_jaco's rollout compiled in 235 s): ~1,400-1,800 s, a whole session's device time on one warm machine.
# Measured 2026-12-22 (fifty-ninth session, H100): the compiles alone took over 10 min (init ~1 min, evaluation
# ~3 min, the training block more than 5.8 min, unfinished when killed), and the step at B = 160 was 771 ms under
# MJX's dense Hessian. 2026-12-23 (sixty-first session, H100, block Hessian): ~3.8 min of compiles, then 70-72 s per
# 10k-frame chunk: 100k frames from cold is two calls on one warm machine (the second resumes).
    # The floor is the learner: 50k updates per learner, ~0.27 ms per learner-update at 10 seeds (MJX.md, H100).
    # e1_<domain>_<task>[_<task>]: the E=1 counterpart of scores_* (walker/quadruped task names), e.g.
    # e1_quadruped_stand_walk twice in a row on a warm machine (~60-70 s per 10k-frame chunk, an estimate).
    # urlb16_<domain>[_<task>...]: scores_* under URLB's replay rule (2026-12-16, H200: E=16 walker from scratch
    # scored 43-70% of the paper that way, learning in steps of 16k frames; docs/RESULTS.md).
    # dmc16_<domain>[_<task>...]: scores_* under dm_control's solver settings (--physics dmc), the paper-scale check
    # of whether `fast` physics costs walker run (2026-12-20: 0.74 of the paper; on CPU dmc and fast were level).
    # 2026-12-22 (H100, fifty-sixth session): ~100 s per 10k-frame chunk of walker run, so 100k is ~3 calls.
    # f32_<domain>[_<task>...]: scores_* with full float32 matmuls (--ddpg.matmul-precision float32, XLA's HIGHEST).
    # The learner's default precision lets XLA use TF32 tensor cores on the H100/H200 (10-bit mantissa); PyTorch
    # 1.7-1.11 did too on Ampere by default, 1.12 on multiplies in float32, and URLB pins no torch version
    # (conda_env.yml: cudatoolkit 11.1, mid-2021). The third suspect for walker run's gap (thirty-eighth session);
    # slower per update than TF32 (not yet measured).
    # e<E>_<domain>[_<task>...]: the same at E envs per seed, e.g. e8_jaco_reach_top_left (jaco at E=1 is 100k control
    # steps of ~39 ms, over an hour of device time; E=8 is 12,500, at the same update-to-data ratio).
    scores_*|urlb16_*|e[0-9]*_*|dmc16_*|f32_*) IFS=_ read -r kind domain rest <<< "$s"
      local flags=(--num-seeds 10 --replay-capacity 100000) envs=16
      [[ $kind =~ ^e([0-9]+)$ ]] && envs=${BASH_REMATCH[1]}
      [ -n "$rest" ] && flags+=(--finetune-tasks $(stage_tasks "$rest"))
      [ "$kind" = urlb16 ] && flags+=(--sample-running-episodes False)
      [ "$kind" = dmc16 ] && flags+=(--physics dmc)
      [ "$kind" = f32 ] && flags+=(--ddpg.matmul-precision float32)
      finetune_from_scratch "$s" "$domain" "$envs" 570 "${flags[@]}" ;;
    # pix_<domain>_<task>[_<seed>x<n>]: issue 5's DrQ-v2 pixel score, from scratch, 100k frames, one task (paper-pixels
    # preset: E=8, batch 256; the replay holds all 50k transitions, 112 episode slots of single uint8 frames, ~1.2 GB
    # per seed). A 10-seed task is ~2,000 s of updates (499 frames/s, H200, thirty-first session): more than one
    # session's 1,800 s of device time, and runs/ does not outlive the machine. Seed i has the same keys and initial
    # state in any batch, and the same run up to float rounding
    # (tests/test_pipeline.py::test_seed_in_batch_equals_seed_alone), so run groups, e.g. pix_walker_stand_1x5 then
    # pix_walker_stand_6x5, each sent again on the warm machine until its summary shows rc=0; scripts/report.py
    # reads the groups' results.csv files together. Size a group from a measured step time (pixel_update_groups).
    # pix_ names --ddpg.conv-impl lax, the conv every pixel score up to the seventy-eighth session ran with (and the
    # program its carried caches hold), now that "auto" means lax_map off CPU.
    # pixmap_<domain>_<task>[_<seed>x<n>]: the same with --ddpg.conv-impl lax_map (one ungrouped conv per vmapped
    # seed, agents/encoder.py): 1.63x lax's gradient step at 10 seeds, level at one (H200, seventy-eighth). A 5-seed
    # group's 10k-frame chunk took 96-104 s (~20 s a seed against 27-37 s alone): 100k frames in three calls, 1,644 s
    # of device time with the start (pixmap_walker_run_1x5, H200, seventy-ninth session); with its carried cache tar
    # hitting, two calls and 1,062 s (pixmap_walker_run_6x5, H200, eightieth session).
    # pixe<E>_<domain>_<task>[_<seed>x<n>]: pixmap_* at E envs per seed; pixe1_ is URLB's one env per seed (the replay
    # then samples finished episodes only, as URLB's does). The check of the suspect for pixel walker flip's +2.1 s.e.
    # over the paper (193 +- 47 against 81 +- 23 at E=8, eighty-fourth session): e.g. pixe1_walker_flip_1x5 beside
    # the E=8 seeds of pixmap_walker_flip_2x5. Not yet run: its wall time is unmeasured, and at E=1 each 10k-frame
    # chunk is 5,000 latency-bound vector steps (states at E=1: 157-159 s a chunk for 10 walker seeds, H100).
    pixe[0-9]*_*) local envs=${s%%_*}; pixel_from_scratch "$s" "${envs#pixe}" lax_map "${s#*_}" ;;
    pixmap_*) pixel_from_scratch "$s" 8 lax_map "${s#pixmap_}" ;;
    pix_*) pixel_from_scratch "$s" 8 lax "${s#pix_}" ;;
    # pre_<domain>_<method>[_<seed>x<n>]: issue 4's 500k-frame scores for one method (10 seeds, or seeds
    # seed..seed+n-1); send it again (warm machine) until its summary shows rc=0. A 100k-frame chunk of 10 seeds is
    # ~220 s (estimate), so ~4 calls per method and domain: more than one session's 1,800 s of device time with the
    # fine-tuning, so the seeds may run as groups (as pix_*: pre_walker_icm_1x5, then pre_walker_icm_6x5).
    pre_*) local rest seed seeds; read -r rest seed seeds <<< "$(seed_group "${s#pre_}")"
      pre "$s" "${rest%%_*}" "${rest#*_}" 570 "$seed" "$seeds" ;;
    *) echo "unknown stage $s"; echo "unknown stage $s" >> "$OUT/unknown_stages.txt" ;;
  esac
}
# A stage written bg:NAME runs in the background beside the next ones; the call waits for all of them before the
# tables. Stages start in the order given, so a bg: stage goes before the stage it should run beside. They share the
# GPU, so never time benchmarks that way. 2026-12-16 (H200, tenth session): bg:e1_walker_stand_run beside
# scores_walker_stand_run starved the latency-bound E=1 run (not one 10k block in 595 s) and slowed the E=16 one;
# run E=1 stages alone.
for s in "$@"; do
  if [[ $s == bg:* ]]; then run_one "${s#bg:}" > "$OUT/${s#bg:}.console" 2>&1 & else run_one "$s"; fi
done
wait
[ -z "${PACK_CACHE:-}" ] || pack_cache
echo; echo "##### tables"; cat "$OUT/summary.txt"
for f in "$OUT"/*.md; do echo "--- $f"; cat "$f"; done
[ ! -s "$OUT/unknown_stages.txt" ] || { cat "$OUT/unknown_stages.txt"; exit 2; }
