#!/usr/bin/env bash
# The GPU measurements behind BENCHMARKS.md, in one call of the device tool (see benchmarks/NOTES.md).
# Run on the GPU machine after `source .dev-wheels/c/install.sh` (../shared/device/prepare-warp-wheels.sh),
# from outside the repository root:   R=$PWD; cd /tmp && bash $R/benchmarks/gpu_run.sh $R PART...
# PART: raycast (kernel variants, block sizes, RangeLibc-size with transfers, one CPU thread),
#       step (full filter step, 1 x 100 up to thousands of runs), sweep (main job + 100 seeds),
#       local (the 100-seed sweep with --executor local --device cuda:0), raycast2 (march-exit against
#       persistent at three block sizes, one CPU thread), sweep100 (the 100-seed sweep with --batch-runs
#       64, the default, and 512, and whether their records agree).
# Tables are appended to $OUT/BENCH.md, logs go to $OUT/*.log.
set -uo pipefail
R=$1; shift
OUT=${OUT:-/tmp/out}
export PYTHONUNBUFFERED=1
B=$OUT/BENCH.md
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.sm,clocks.max.sm --format=csv
python3 -c "import warp as wp; wp.config.quiet = True; wp.init(); print('warp', wp.__version__, wp.get_device('cuda:0').name)"
for part in "$@"; do
  case $part in
    raycast)
      python3 $R/benchmarks/bench_raycast.py --device cuda:0 --append $B 2>&1 | tee -a $OUT/raycast.log
      for bd in 64 128 512; do
        python3 $R/benchmarks/bench_raycast.py --device cuda:0 --methods march,march-exit,march-exit-tiled \
          --block-dim $bd --transfer-rays 0 --sample 512 2>&1 | tee -a $OUT/raycast.log
      done
      python3 $R/benchmarks/bench_raycast.py --device cuda:0 --rays 67108864 --methods dda,march-exit --repeats 10 \
        --transfer-rays 0 --append $B 2>&1 | tee -a $OUT/raycast.log
      python3 $R/benchmarks/bench_raycast.py --device cuda:0 --rays 200000 --append $B 2>&1 | tee -a $OUT/raycast.log
      python3 $R/benchmarks/bench_raycast.py --device cpu --rays 262144 --repeats 5 --transfer-rays 0 --append $B \
        2>&1 | tee -a $OUT/raycast.log
      ;;
    raycast2)
      for bd in 64 128 256; do
        python3 $R/benchmarks/bench_raycast.py --device cuda:0 --methods march-exit,persistent,interleave4 --block-dim $bd \
          --transfer-rays 0 --append $B 2>&1 | tee -a $OUT/raycast.log
      done
      python3 $R/benchmarks/bench_raycast.py --device cpu --rays 262144 --repeats 5 --transfer-rays 0 \
        --methods dda,march,march-exit,interleave4 --append $B 2>&1 | tee -a $OUT/raycast.log
      ;;
    sweep100)
      # the issue's command (--executor local is the default; on one GPU it runs in this process)
      python3 $R/benchmarks/bench_sweep.py $R/datasets --device cuda:0 --jobs sweep --extra "--executor local" \
        --out-dir /tmp/b64 --timeout ${SWEEP_TIMEOUT:-150} --append $B 2>&1 | tee -a $OUT/sweep.log
      python3 $R/benchmarks/bench_sweep.py $R/datasets --device cuda:0 --jobs sweep \
        --extra "--executor local --batch-runs 512" --out-dir /tmp/b512 --timeout ${SWEEP_TIMEOUT:-150} --append $B \
        2>&1 | tee -a $OUT/sweep.log
      python3 - <<'PY' 2>&1 | tee -a $OUT/sweep.log
import json, os
def load(p):
    out = {}
    if os.path.exists(p):
        for line in open(p):
            if line.strip():
                r = json.loads(line); r.pop("elapsed_s", None); out[r["run_id"]] = r
    return out
a, b = load("/tmp/b64/sweep-100/runs.jsonl"), load("/tmp/b512/sweep-100/runs.jsonl")
same = sum(1 for k in a if k in b and a[k] == b[k])
print(f"records: batch-runs 64: {len(a)}, batch-runs 512: {len(b)}, in both and identical but elapsed_s: {same}")
PY
      ;;
    step)
      python3 $R/benchmarks/bench_step.py --device cuda:0 --append $B 2>&1 | tee -a $OUT/step.log
      ;;
    sweep)
      python3 $R/benchmarks/bench_sweep.py $R/datasets --device cuda:0 --out-dir /tmp/bsweep --timeout ${SWEEP_TIMEOUT:-240} --append $B \
        2>&1 | tee -a $OUT/sweep.log
      ;;
    local)
      python3 $R/benchmarks/bench_sweep.py $R/datasets --device cuda:0 --jobs sweep --extra "--executor local" \
        --out-dir /tmp/blocal --timeout ${SWEEP_TIMEOUT:-240} --append $B 2>&1 | tee -a $OUT/sweep.log
      python3 - <<'PY' 2>&1 | tee -a $OUT/sweep.log
import json
def load(p):
    out = {}
    for line in open(p):
        if line.strip():
            r = json.loads(line); r.pop("elapsed_s", None); out[r["run_id"]] = r
    return out
a, b = load("/tmp/bsweep/sweep-100/runs.jsonl"), load("/tmp/blocal/sweep-100/runs.jsonl")
same = sum(1 for k in a if k in b and a[k] == b[k])
print(f"records: in-process {len(a)}, --executor local {len(b)}, identical but elapsed_s: {same}")
PY
      ;;
    *) echo "unknown part $part" ;;
  esac
done
