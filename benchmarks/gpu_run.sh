#!/usr/bin/env bash
# The GPU measurements behind BENCHMARKS.md, in one call of the device tool (see benchmarks/NOTES.md).
# Run on the GPU machine after `source .dev-wheels/c/install.sh` (../shared/device/prepare-warp-wheels.sh),
# from outside the repository root:   R=$PWD; cd /tmp && bash $R/benchmarks/gpu_run.sh $R PART...
# The device tool sends the session's own checkout; to measure another branch, carry its tree as an ignored
# folder (as on 2026-12-15: `git archive HEAD -- . ':!datasets' ':!tests' ':!docs'` into .dev-wheels/tree,
# installed by `cd .dev-wheels/tree && source ../c/install.sh`, with DATASETS=<checkout>/datasets).
# PART (in the order given; each bounded by its own time limit):
#   warm      1-seed sweeps of one recording (both map designs), so that kernel compilation stays out of the timed sweeps
#   sweep     `bench sweep` of `sweep DATASETS --seeds 100 --map shared` (the paper's design) end to end (fresh process, report included) with the
#             default batch size (sized from memory), nvidia-smi sampled every 200 ms
#   sweep64   the same with --batch-runs 64 (the old fixed size), and whether the two stores hold the same records
#             field by field (run after sweep)
#   sweep512  the same with --batch-runs 512 (the 2026-12-13 H200 row of BENCHMARKS.md's *Sweep*), records compared
#             with sweep's (run after sweep)
#   executors bench_sweep_executors.py: `sweep DATASETS --seeds 20 --map shared` in this process on cuda:0 and with 1, 2
#             and 4 worker processes on the GPU, fresh processes, records compared, after a tiny sweep's records on the CPU
#             and each configuration (--check; docs/CLUSTER.md's table, BENCHMARKS.md *Sweep on CPU workers and one GPU*);
#             JSON in $OUT/bench_sweep_executors.json
#   schedule  bench_schedule.py: the same sweep in process, engine time against evaluation time, overlap on/off
#   hostsync  bench_hostsync.py: host enqueue time against device time of the step loop at sweep batch sizes
#   raycast   every ray-casting variant (16.8 M queries), the fast ones at 64 and 128 threads a block, the fastest
#             with host transfers (pageable, pinned, pinned + CUDA graph) at 1e4, 2e5 and 1e6 queries, one CPU thread
#   raycastx  the 2026-12-13 ray-casting extras (BENCHMARKS.md *Ray casting*): march-exit at 512 threads a block, dda and
#             march-exit on 67,108,864 queries, the RangeLibc-sized 200,000 queries (march-exit-tiled kernel time and with
#             pageable transfers), and the CPU thread's march-exit-tiled, two-level and persistent
#   step      bench step (the full filter step, 1 x 100 up to 4000 x 1000 runs x particles) and its curve
#             ($OUT/step-curve.png, as benchmarks/step-curve-h100.png)
#   particle  the same 100-seed sweep with the per-particle-map design (`--map particle`), end to end
#   reallog   `sweep LOG --seeds 100 --hijacks 3 --map particle` of real CARMEN logs (REALLOGS, default csail fhw)
#   hijackp   the marked hijack of hallway-elevator, HIJACKP_SEEDS (10) seeds, `--map particle` (issue 11 item 6);
#             with HIJACKP_PROFILE=1 under cProfile (session 5's row: the time in Engine.results' copies), the
#             profile's top functions in $OUT/hijackp.log and the profile in $OUT/hijackp.prof
#   evalgpu   `eval` of every CARMEN log, 10 seeds, `--map particle` (issue 11's accuracy table on the GPU)
#   study     benchmarks/study.sh (issue 14) with STUDY_SEEDS (100) and STUDY_SETS ("shipped heldout"); recordings
#             simulated beforehand (study.sh's layout) may be carried in .dev-wheels/study/recordings
#   report    bench_report.py: `magslam-warp report` of the sweep part's store in a fresh process, 3 times (after sweep),
#             then each figure process alone as 16 workers make them (--figure-parts 16: the dearest one is the
#             figures' critical path on a host with the cores)
#   startup   bench_startup.py --device cuda:0: the CLI's imports, wp.init (CUDA), the kernels' load (after warm)
#   gprofile  profile_sweep.py on cuda:0: where the time of a sweep goes, per engine stage (every stage synchronised,
#             steps uncaptured), engine set-up, copy-back, evaluation and the rest; the paper design at GPROFILE_SEEDS
#             (100) seeds and the particle design at GPROFILE_PSEEDS (10), one process each, no report; JSON in $OUT
#   waves     the particle design's chunks run together (run_batch's waves, one CUDA stream an engine) against one
#             after the other: `sweep hallway-elevator.txt --seeds WAVES_SEEDS (30) --map particle` with the default
#             tasks (60 runs: until session 9 int32-capped chunks of 29, 29 and 2 in one wave; since the map arrays
#             hold a map a row, one chunk of 60, the memory's 66) and with --batch-runs 29 (a chunk a task), both
#             timed end to end (no report), and their records compared field by field
#   overlap   issue 15 items 1-2 (session 6): `bench sweep` of the paper design's 100-seed sweep with --overlap on (each
#             batch's evaluation and store writes in a background thread while the next batch runs; forked planning)
#             and --overlap off (in turn), nvidia-smi sampled, records compared field by field; then profile_sweep.py
#             with and without --overlap (captured steps): the host between batches, before the first and after the last
#   signs     issue 15 (session 9): the odometry sign test's scoring (odometry_sign=auto) of every shipped recording and
#             CARMEN log on the CPU and on cuda:0 (bench_odometry_sign.py), whether both decide alike, and a synthetic
#             3-hour 40 Hz 1081-beam log on cuda:0 (timing only); then a CPU sweep's scoring before its first batch, in
#             one process against 16 forked ones
#   cudatests issue 15 (session 9): the kernel tests of the map-a-row layout and the sign test on cuda:0 (each
#             kernel against its NumPy reference, both devices; the six 23170^2 maps past cell 2^31 on the GPU, 17 GB);
#             since session 10 also the slab copies of forks and snapshots (test_kernels_slab_copy.py)
#   forks     issue 15 (session 10): bench_forks.py on cuda:0: one entry's forks (1, 25, 200 with one map a run; 1, 25,
#             100 with a map per particle), then its snapshots, copied by the engine's batched launches against the former
#             per-fork and per-snapshot copies, host time (until the call returns) and total (synchronised), the state
#             compared byte for byte
# DATASETS defaults to $R/datasets. Tables are appended to $OUT/BENCH.md, logs go to $OUT/*.log.
set -uo pipefail
R=$1; shift
OUT=${OUT:-/tmp/out}
DATASETS=${DATASETS:-$R/datasets}
CARMEN=${CARMEN:-$R/.dev-wheels/carmen}   # the real logs (../shared does not travel: copy them into a carried folder)
export PYTHONUNBUFFERED=1
B=$OUT/BENCH.md
mkdir -p "$OUT"
nvidia-smi --query-gpu=name,memory.total,driver_version,clocks.sm,clocks.max.sm --format=csv
python3 -c "import warp as wp; wp.config.log_level = wp.LOG_WARNING; wp.init(); print('warp', wp.__version__, wp.get_device('cuda:0').name)"

smi_start() {   # sample GPU utilisation into $OUT/smi-$1.csv until smi_stop
  nvidia-smi --query-gpu=timestamp,utilization.gpu,utilization.memory,memory.used --format=csv,noheader,nounits \
    -lms 200 > "$OUT/smi-$1.csv" 2>/dev/null &
  SMI=$!
}
smi_stop() {
  kill "$SMI" 2>/dev/null; wait "$SMI" 2>/dev/null
  python3 - "$OUT/smi-$1.csv" "$1" <<'PY' 2>&1 | tee -a "$OUT/sweep.log"
import sys
rows = [line.split(",") for line in open(sys.argv[1]) if line.count(",") >= 3]
util = [float(r[1]) for r in rows if r[1].strip().replace(".", "").isdigit()]
mem = [float(r[3]) for r in rows if r[3].strip().replace(".", "").isdigit()]
if util:
    busy = [u for u in util if u > 0]
    print(f"nvidia-smi {sys.argv[2]}: {len(util)} samples at 200 ms, GPU utilisation mean {sum(util) / len(util):.1f} %, "
          f"mean over samples > 0 % {sum(busy) / max(1, len(busy)):.1f} %, samples >= 80 %: "
          f"{100 * sum(u >= 80 for u in util) / len(util):.0f} %, peak memory used {max(mem):.0f} MiB")
PY
}
records_rate() { # records in a store and the span of their write times (a sweep stopped at its limit still counts)
  python3 - "$1" <<'PY'
import json, os, sys
f = os.path.join(sys.argv[1], "runs.jsonl")
recs = [json.loads(l) for l in open(f) if l.strip()] if os.path.exists(f) else []
print(f"{sys.argv[1]}: {len(recs)} records" + (f", loop closed {sum(bool(r.get('loop_closed')) for r in recs)}" if recs else ""))
PY
}
compare() {     # records of two stores, field by field but elapsed_s
  python3 - "$1" "$2" <<'PY' 2>&1 | tee -a "$OUT/sweep.log"
import json, os, sys
def load(p):
    out = {}
    f = os.path.join(p, "runs.jsonl")
    if os.path.exists(f):
        for line in open(f):
            if line.strip():
                r = json.loads(line); r.pop("elapsed_s", None); out[r["run_id"]] = r
    return out
a, b = load(sys.argv[1]), load(sys.argv[2])
same = sum(1 for k in a if k in b and a[k] == b[k])
diff = [k for k in a if k in b and a[k] != b[k]][:3]
print(f"records: {sys.argv[1]} {len(a)}, {sys.argv[2]} {len(b)}, in both and identical but elapsed_s: {same}"
      + (f"; first differing: {diff}" if diff else ""))
PY
}
sweep_batch() { # the paper sweep at a fixed batch of $1 runs (limit $2 s), its records against the default batch's
  smi_start b$1
  timeout 300 python3 $R/benchmarks/bench_sweep.py "$DATASETS" --device cuda:0 --jobs sweep --extra "--map shared --batch-runs $1" \
    --out-dir /tmp/b$1 --timeout $2 --append $B 2>&1 | tee -a $OUT/sweep.log
  smi_stop b$1
  compare /tmp/bauto/sweep-100 /tmp/b$1/sweep-100
}

for part in "$@"; do
  case $part in
    warm)       # a fresh machine has an empty kernel cache: compile the engine's kernels outside the timings
      timeout ${WARM_TIMEOUT:-200} python3 -m magslam_warp.cli.main sweep "$DATASETS/office-loop.mcap" --seeds 1 --device cuda:0 \
        --map shared --no-report --out /tmp/warm 2>&1 | tail -3 | tee -a $OUT/warm.log
      timeout ${WARM_TIMEOUT:-200} python3 -m magslam_warp.cli.main sweep "$DATASETS/office-loop.mcap" --seeds 1 --device cuda:0 \
        --map particle --hijacks 1 --no-report --out /tmp/warm-particle 2>&1 | tail -3 | tee -a $OUT/warm.log
      ;;
    sweep)
      smi_start auto
      timeout 300 python3 $R/benchmarks/bench_sweep.py "$DATASETS" --device cuda:0 --jobs sweep --extra "--map shared" --out-dir /tmp/bauto \
        --timeout ${SWEEP_TIMEOUT:-240} --append $B 2>&1 | tee -a $OUT/sweep.log
      smi_stop auto
      ;;
    sweep64)
      sweep_batch 64 ${SWEEP64_TIMEOUT:-200}
      ;;
    sweep512)
      sweep_batch 512 ${SWEEP512_TIMEOUT:-200}
      ;;
    executors)  # in process against 1, 2 and 4 worker processes on the one GPU (docs/CLUSTER.md)
      timeout ${EXECUTORS_TIMEOUT:-480} python3 $R/benchmarks/bench_sweep_executors.py "$DATASETS" --seeds 20 \
        --extra "--map shared" --configs "cuda:0;auto@1;auto@2;auto@4" --budget-s ${EXECUTORS_BUDGET:-420} --check \
        --out $OUT 2>&1 | tee -a $OUT/executors.log
      ;;
    schedule)
      timeout 300 python3 $R/benchmarks/bench_schedule.py "$DATASETS" --seeds 100 --device cuda:0 --batch-runs auto \
        --overlap on,off --out-dir /tmp/bsched --timeout 140 --append $B 2>&1 | tee -a $OUT/schedule.log
      ;;
    hostsync)
      timeout 120 python3 $R/benchmarks/bench_hostsync.py "$DATASETS/hallway-elevator.txt" --device cuda:0 \
        --runs 64,400,800 --append $B 2>&1 | tee -a $OUT/hostsync.log
      ;;
    raycast)
      timeout 200 python3 $R/benchmarks/bench_raycast.py --device cuda:0 --transfer-rays 10000,200000,1000000 \
        --append $B 2>&1 | tee -a $OUT/raycast.log
      for bd in 64 128; do
        timeout 100 python3 $R/benchmarks/bench_raycast.py --device cuda:0 --block-dim $bd --transfer-rays 0 \
          --methods march-exit,persistent,march-quad,persistent-quad --append $B 2>&1 | tee -a $OUT/raycast.log
      done
      timeout 100 python3 $R/benchmarks/bench_raycast.py --device cpu --rays 262144 --repeats 3 --transfer-rays 0 \
        --methods dda,march,march-exit,interleave4,march-quad --append $B 2>&1 | tee -a $OUT/raycast.log
      ;;
    raycastx)   # the 2026-12-13 measurements that the raycast part does not repeat
      timeout 100 python3 $R/benchmarks/bench_raycast.py --device cuda:0 --block-dim 512 --transfer-rays 0 \
        --methods march-exit --append $B 2>&1 | tee -a $OUT/raycast.log
      timeout 150 python3 $R/benchmarks/bench_raycast.py --device cuda:0 --rays 67108864 --transfer-rays 0 \
        --methods dda,march-exit --append $B 2>&1 | tee -a $OUT/raycast.log
      timeout 100 python3 $R/benchmarks/bench_raycast.py --device cuda:0 --rays 200000 --transfer-rays 200000 \
        --methods march-exit-tiled --append $B 2>&1 | tee -a $OUT/raycast.log
      timeout 100 python3 $R/benchmarks/bench_raycast.py --device cpu --rays 262144 --repeats 3 --transfer-rays 0 \
        --methods march-exit-tiled,two-level,persistent --append $B 2>&1 | tee -a $OUT/raycast.log
      ;;
    report)     # the report alone on the sweep part's 1400-record store, fresh processes (run after sweep)
      timeout 200 python3 $R/benchmarks/bench_report.py /tmp/bauto/sweep-100 --seeds 100 --store /tmp/brep \
        --repeat 3 --figure-parts 16 --append $B 2>&1 | tee -a $OUT/report.log
      ;;
    startup)    # issue 15 item 3 (session 6): start-up before the first batch, fresh processes
      timeout 120 python3 $R/benchmarks/bench_startup.py --device cuda:0 --repeat 3 --append $B 2>&1 | tee -a $OUT/startup.log
      ;;
    step)
      timeout 300 python3 $R/benchmarks/bench_step.py --device cuda:0 --append $B 2>&1 | tee -a $OUT/step.log
      python3 $R/benchmarks/plot_step_curve.py $B $OUT/step-curve.png --title "bench step, $(nvidia-smi --query-gpu=name \
        --format=csv,noheader | head -1)" 2>&1 | tee -a $OUT/step.log
      ;;
    particle)   # the per-particle-map design (GMapping's filter, `--map particle`) on the same 100-seed sweep
      smi_start particle
      timeout $(( ${PARTICLE_TIMEOUT:-300} + 30 )) python3 $R/benchmarks/bench_sweep.py "$DATASETS" --device cuda:0 --jobs sweep \
        --extra "--map particle" --out-dir /tmp/bparticle --timeout ${PARTICLE_TIMEOUT:-300} --append $B 2>&1 | tee -a $OUT/particle.log
      smi_stop particle
      records_rate /tmp/bparticle/sweep-100 | tee -a $OUT/particle.log
      ;;
    reallog)    # 100 seeds of real CARMEN logs, 3 injected solvable hijacks each, per-particle maps (CARMEN=folder)
      for log in ${REALLOGS:-csail fhw}; do
        smi_start "real-$log"
        timeout $(( ${REALLOG_TIMEOUT:-200} + 30 )) python3 $R/benchmarks/bench_sweep.py "$CARMEN/${log}_raw.log.gz" --device cuda:0 \
          --jobs sweep --extra "--map particle --hijacks 3" --out-dir /tmp/breal-$log --timeout ${REALLOG_TIMEOUT:-200} \
          --append $B 2>&1 | tee -a $OUT/reallog.log
        smi_stop "real-$log"
        records_rate /tmp/breal-$log/sweep-100 | tee -a $OUT/reallog.log
        cp /tmp/breal-$log/sweep-100/report/report.md $OUT/reallog-$log-report.md 2>/dev/null
      done
      ;;
    hijackp)    # issue 11 item 6: the marked hijack of hallway-elevator, HIJACKP_SEEDS (10) seeds, the full particle design
      prof=""; [ "${HIJACKP_PROFILE:-0}" = 1 ] && prof="-m cProfile -o $OUT/hijackp.prof"
      timeout ${HIJACKP_TIMEOUT:-300} python3 $prof -m magslam_warp.cli.main sweep "$DATASETS/hallway-elevator.txt" --seeds ${HIJACKP_SEEDS:-10} --hijacks marked \
        --map particle --device cuda:0 --out /tmp/bhijackp 2>&1 | tail -12 | tee -a $OUT/hijackp.log; records_rate /tmp/bhijackp | tee -a $OUT/hijackp.log; cp /tmp/bhijackp/report/report.md $OUT/hijackp-report.md 2>/dev/null
      [ -n "$prof" ] && python3 -c "import pstats; pstats.Stats('$OUT/hijackp.prof').sort_stats('tottime').print_stats(25)" \
        2>&1 | tail -40 | tee -a $OUT/hijackp.log
      ;;
    evalgpu)    # issue 11's accuracy table on the GPU: 10 seeds of every CARMEN log, per-particle maps
      timeout ${EVAL_TIMEOUT:-400} python3 -m magslam_warp.cli.main eval $CARMEN/*_raw.log.gz --seeds 10 --mode laser \
        --map particle --device cuda:0 --no-isolate --out /tmp/bevalgpu 2>&1 | tail -30 | tee -a $OUT/evalgpu.log
      cp /tmp/bevalgpu/*.md $OUT/ 2>/dev/null
      ;;
    study)      # issue 14's study (benchmarks/study.sh): STUDY_SEEDS (100), STUDY_SETS, STUDY_KINDS; held-out first
      mkdir -p /tmp/study; [ -d "$R/.dev-wheels/study/recordings" ] && cp -r "$R/.dev-wheels/study/recordings" /tmp/study/
      SEEDS=${STUDY_SEEDS:-100} SETS=${STUDY_SETS:-"heldout shipped"} DEVICE=cuda:0 \
        KINDS=${STUDY_KINDS:-"hallway-elevator office-loop-2laps hallway office-loop"} \
        MAGSLAM="python3 -m magslam_warp.cli.main" PYTHON=python3 \
        timeout ${STUDY_TIMEOUT:-500} bash $R/benchmarks/study.sh /tmp/study > $OUT/study.log 2>&1
      echo "study.sh exit $?" >> $OUT/study.log
      # the pooled table of every store, also of a study stopped at its limit (a store's finished runs count)
      python3 $R/benchmarks/study_table.py $(ls -d /tmp/study/*/ | grep -v recordings) > $OUT/study-table.md 2>> $OUT/study.log
      tail -40 $OUT/study-table.md
      ;;
    gprofile)   # where a GPU sweep's time goes (issue 15): stages, set-up, copy-back, evaluation, host rest
      rm -rf /tmp/gprof-shared /tmp/gprof-particle
      timeout ${GPROFILE_TIMEOUT:-240} python3 $R/benchmarks/profile_sweep.py "$DATASETS" --seeds ${GPROFILE_SEEDS:-100} \
        --map shared --workers 1 --device cuda:0 --no-report --out /tmp/gprof-shared --json $OUT/gprofile-shared.json \
        2>&1 | tail -45 | tee -a $OUT/gprofile.log
      timeout ${GPROFILE_PTIMEOUT:-300} python3 $R/benchmarks/profile_sweep.py "$DATASETS" --seeds ${GPROFILE_PSEEDS:-10} \
        --map particle --workers 1 --device cuda:0 --no-report --out /tmp/gprof-particle \
        --json $OUT/gprofile-particle.json 2>&1 | tail -45 | tee -a $OUT/gprofile.log
      ;;
    waves)      # chunks of the particle design together on streams vs one after the other (same records)
      rm -rf /tmp/bwaves-waves /tmp/bwaves-single
      for mode in waves single; do
        extra=""; [ $mode = single ] && extra="--batch-runs 29"
        t0=$(date +%s.%N)
        timeout ${WAVES_TIMEOUT:-200} python3 -m magslam_warp.cli.main sweep \
          "$DATASETS/hallway-elevator.txt" --seeds ${WAVES_SEEDS:-30} --map particle --device cuda:0 --no-report $extra \
          --out /tmp/bwaves-$mode 2>&1 | tail -2 | tee -a $OUT/waves.log
        echo "waves $mode: $(python3 -c "print(round($(date +%s.%N) - $t0, 1))") s wall (fresh process, no report)" \
          | tee -a $OUT/waves.log
        records_rate /tmp/bwaves-$mode | tee -a $OUT/waves.log
      done
      compare /tmp/bwaves-waves /tmp/bwaves-single | tee -a $OUT/waves.log
      ;;
    overlap)    # the host's work beside the device (issue 15 items 1-2): overlapped vs in turn, same records
      rm -rf /tmp/boverlap-on /tmp/boverlap-off /tmp/gprof-ov-on /tmp/gprof-ov-off
      for ov in on off; do
        smi_start overlap-$ov
        timeout $(( ${OVERLAP_TIMEOUT:-200} + 30 )) python3 $R/benchmarks/bench_sweep.py "$DATASETS" --device cuda:0 --jobs sweep \
          --extra "--map shared --overlap $ov" --out-dir /tmp/boverlap-$ov --timeout ${OVERLAP_TIMEOUT:-200} --append $B \
          2>&1 | tee -a $OUT/overlap.log
        smi_stop overlap-$ov
      done
      compare /tmp/boverlap-on/sweep-100 /tmp/boverlap-off/sweep-100 | tee -a $OUT/overlap.log
      for ov in on off; do
        flag=""; [ $ov = on ] && flag="--overlap"
        timeout ${OVERLAP_PTIMEOUT:-150} python3 $R/benchmarks/profile_sweep.py "$DATASETS" --seeds 100 --map shared \
          --workers 1 --device cuda:0 --captured --no-report $flag --out /tmp/gprof-ov-$ov \
          --json $OUT/gprofile-overlap-$ov.json 2>&1 | tail -20 | tee -a $OUT/overlap.log
      done
      ;;
    signs)      # the odometry sign test's scoring per device, decisions compared (issue 15, session 9)
      timeout ${SIGNS_TIMEOUT:-300} python3 $R/benchmarks/bench_odometry_sign.py "$DATASETS"/*.txt "$DATASETS"/*.mcap \
        $CARMEN/*_raw.log.gz --devices cpu,cuda:0 --long 432000,1081 --forked 16 --append $B 2>&1 | tee -a $OUT/signs.log
      ;;
    cudatests)  # the kernels that index maps, and the sign test, on the GPU (issue 15, session 9); run from /tmp so that
                # the installed package, with kernels/ mapped in, is imported rather than the checkout's magslam_warp/
      (cd /tmp && timeout ${CUDATESTS_TIMEOUT:-400} python3 -m pytest -q -p no:cacheprovider $R/tests/test_kernels_big_maps.py \
        $R/tests/test_odometry_sign.py $R/tests/test_kernels_mapping.py $R/tests/test_kernels_particle_maps.py \
        $R/tests/test_kernels_laser.py $R/tests/test_kernels_hijack.py $R/tests/test_kernels_map_readback.py \
        $R/tests/test_kernels_globalsearch.py $R/tests/test_kernels_loopsearch.py $R/tests/test_kernels_slab_copy.py $R/tests/test_engine_forks.py \
        $R/tests/test_engine.py 2>&1 | tail -15) \
        | tee -a $OUT/cudatests.log
      ;;
    forks)      # an entry's fork and snapshot copies on the GPU (issue 15, session 10): batched against the former copies
      timeout ${FORKS_TIMEOUT:-150} python3 $R/benchmarks/bench_forks.py "$DATASETS/office-loop.mcap" --device cuda:0 \
        --map shared --parents 1,25,200 --repeat 5 --append $B 2>&1 | tee -a $OUT/forks.log
      timeout ${FORKS_TIMEOUT:-150} python3 $R/benchmarks/bench_forks.py "$DATASETS/office-loop.mcap" --device cuda:0 \
        --map particle --parents 1,25,100 --repeat 5 --append $B 2>&1 | tee -a $OUT/forks.log
      ;;
    *) echo "unknown part $part" ;;
  esac
done
