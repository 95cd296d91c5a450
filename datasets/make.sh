#!/usr/bin/env bash
# Regenerate the shipped recordings from the simulator (deterministic: same seed, same arrays).
# Usage: datasets/make.sh            (uses `magslam-warp` on PATH; MAGSLAM="python -m magslam_warp.cli.main" also works)
set -euo pipefail
cd "$(dirname "$0")"
MAGSLAM=${MAGSLAM:-magslam-warp}

# The paper's Fig. 4 experiment: segment 1 left to right, HIJACK, segment 2 into the elevator lobby.
$MAGSLAM simulate hallway-elevator.txt  --world hallway-elevator --seed 1 --format text
# No marked hijack (a sweep injects hijacks into these).
$MAGSLAM simulate hallway.mcap          --world hallway          --seed 2 --format mcap
$MAGSLAM simulate office-loop.mcap      --world office-loop      --seed 3 --format mcap
ls -l hallway-elevator.txt hallway.mcap office-loop.mcap
