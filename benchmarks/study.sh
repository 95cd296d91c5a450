#!/usr/bin/env bash
# The study of issue 14: laser vs laser + magnetic at scale, on identical seeds.
#
#   benchmarks/study.sh [OUT]          (default OUT=study-out; needs a CUDA GPU for 100 seeds)
#
# Sets of recordings (each a folder of OUT/recordings/, each swept into OUT/<set>/):
#   shipped   datasets/ as shipped (hallway-elevator: its marked hijack; hallway, office-loop:
#             3 injected solvable hijack points each). The filter's defaults were chosen on these.
#   dev       5 fresh worlds of each kind, world seeds 11-15 (may be looked at while tuning).
#   heldout   5 fresh worlds of each kind, world seeds 1001-1005: NEVER used while tuning; the
#             numbers to quote. Kinds: hallway, hallway-elevator, office-loop, and office-loop
#             driven twice (--set laps=2: the second lap revisits the first lap's lane, so a
#             hijack there drops the robot where the magnetic map has data).
# Each sweep: SEEDS filter seeds (0..SEEDS-1), modes laser and laser+mag on identical seeds,
# every recording's marked hijack, or POINTS injected hijack points chosen by the solvable rule
# (sweep --hijack-rule solvable, the default: the robot reappears on ground mapped before the
# hijack), gap 100 steps. Reports land in OUT/<set>/report/ (report.md, summary.json, paired.csv,
# hijacks.csv: per point the mapped fraction, magnetic coverage and laser ambiguity), and the
# pooled table per world kind and magnetic coverage in OUT/table.md.
# MAP (default shared) is the map design: the paper's filter, whose claim the study tests (the
# commands' own default is --map particle, GMapping's filter, the best measured on real logs).
#
# Cost (measured 2026-12-15 on one NVIDIA H100, Warp 1.20.1, MAP=shared): SETS=heldout at SEEDS=100,
# 20 recordings, 10,000 records with reports, 291 s (34 records/s); the shipped set is the 100-seed
# sweep of datasets/ (1400 records, 42.7 s). --device auto takes every GPU of the machine. The two kinds
# where the magnetic map covers the reappearance: KINDS="hallway-elevator office-loop-2laps"
set -euo pipefail
OUT=${1:-study-out}
SEEDS=${SEEDS:-100}
POINTS=${POINTS:-3}
DEVICE=${DEVICE:-auto}
MAP=${MAP:-shared}
SETS=${SETS:-"shipped dev heldout"}
KINDS=${KINDS:-"hallway-elevator hallway office-loop office-loop-2laps"}   # world kinds of dev / heldout
MAGSLAM=${MAGSLAM:-magslam-warp}
PYTHON=${PYTHON:-python}
WORKERS=${WORKERS:-}
HERE=$(cd "$(dirname "$0")/.." && pwd)
mkdir -p "$OUT/recordings"

simulate_set() {   # simulate_set NAME SEED...
  local name=$1; shift
  local dir="$OUT/recordings/$name"
  mkdir -p "$dir/hallway" "$dir/hallway-elevator" "$dir/office-loop" "$dir/office-loop-2laps"
  for s in "$@"; do
    [ -f "$dir/hallway/hallway-s$s.mcap" ] || $MAGSLAM simulate "$dir/hallway/hallway-s$s.mcap" --world hallway --seed "$s"
    [ -f "$dir/hallway-elevator/hallway-elevator-s$s.mcap" ] || \
      $MAGSLAM simulate "$dir/hallway-elevator/hallway-elevator-s$s.mcap" --world hallway-elevator --seed "$s"
    [ -f "$dir/office-loop/office-loop-s$s.mcap" ] || \
      $MAGSLAM simulate "$dir/office-loop/office-loop-s$s.mcap" --world office-loop --seed "$s"
    [ -f "$dir/office-loop-2laps/office-loop-2laps-s$s.mcap" ] || \
      $MAGSLAM simulate "$dir/office-loop-2laps/office-loop-2laps-s$s.mcap" --world office-loop --seed "$s" --set laps=2
  done
}

sweep() {   # sweep STORE HIJACKS PATH...: one results store, resumed when it exists
  local store=$1 hijacks=$2; shift 2
  local resume=()
  [ -f "$store/config.json" ] && resume=(--resume)
  $MAGSLAM sweep "$@" --seeds "$SEEDS" --hijacks "$hijacks" --map "$MAP" --device "$DEVICE" ${WORKERS:+--workers "$WORKERS"} \
    --out "$store" "${resume[@]}"
  stores+=("$store")
}

stores=()
for set in $SETS; do
  case $set in
    shipped)
      sweep "$OUT/shipped-marked" auto "$HERE/datasets/hallway-elevator.txt"
      sweep "$OUT/shipped-injected" "$POINTS" "$HERE/datasets/hallway.mcap" "$HERE/datasets/office-loop.mcap";;
    dev|heldout)
      if [ "$set" = dev ]; then simulate_set dev 11 12 13 14 15; else simulate_set heldout 1001 1002 1003 1004 1005; fi
      for kind in $KINDS; do
        if [ "$kind" = hallway-elevator ]; then h=auto; else h=$POINTS; fi
        sweep "$OUT/$set-$kind" "$h" "$OUT/recordings/$set/$kind"
      done;;
    *) echo "unknown set $set (shipped, dev, heldout)" >&2; exit 2;;
  esac
done
"$PYTHON" "$HERE/benchmarks/study_table.py" "${stores[@]}" > "$OUT/table.md"
cat "$OUT/table.md"
