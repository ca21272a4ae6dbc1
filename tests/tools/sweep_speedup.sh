#!/usr/bin/env bash
# Parallel speed-up of `auv-dive sweep` (issue 15): 20 runs of 10 s, 1 worker vs 2 workers.
# Usage: tests/tools/sweep_speedup.sh [OUTDIR]   (prints wall times and the load average around each)
set -euo pipefail
OUT=${1:-$(mktemp -d)}
ARGS=(--seeds 0-19 --set duration=10 --no-figures --quiet)
for w in 1 2; do
  rm -rf "$OUT/w$w"
  l0=$(cut -d' ' -f1-3 /proc/loadavg)
  t0=$(date +%s.%N)
  auv-dive sweep --out "$OUT/w$w" --workers "$w" "${ARGS[@]}"
  t1=$(date +%s.%N)
  l1=$(cut -d' ' -f1-3 /proc/loadavg)
  echo "workers=$w wall_s=$(echo "$t1 - $t0" | bc) load_before=[$l0] load_after=[$l1]"
done
