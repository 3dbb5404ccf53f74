#!/bin/bash
# The sensors' same-run pairs of docs/benchmarks.md §9 ("The sensors' fixed cost at one vehicle"): an older checkout
# (its backend through PYTHONPATH) and this one alternated, process by process, the load average before each run.
# Usage: bench/sensor_pairs.sh /tmp/old-sensk18 [pairs]   (git worktree add /tmp/old-sensk18 b0bb73a, first)
set -e
OLD=${1:?the older checkout (git worktree add DIR COMMIT)}/backend
PAIRS=${2:-3}
cd "$(dirname "$0")/.."
run() {  # label, command...
  local label=$1; shift
  for code in old this; do
    echo "=== $label $code $(date +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg)"
    if [ $code = old ]; then PYTHONPATH=$OLD "$@"; else "$@"; fi
  done
}
for pair in $(seq "$PAIRS"); do
  run "replay1 pair$pair" .venv/bin/python bench/core_costs.py --vehicles 1 --steps 300 --sensors-replay 9 --json
  run "flight1 pair$pair" .venv/bin/python bench/core_costs.py --vehicles 1 --steps 300 --alternate 20 --json
  run "envs pair$pair" .venv/bin/python bench/envs.py --steps 400 --rounds 5
done
for pair in $(seq "$PAIRS"); do
  run "replay100 pair$pair" .venv/bin/python bench/core_costs.py --vehicles 100 --steps 150 --sensors-replay 9 --json
  run "flight100 pair$pair" .venv/bin/python bench/core_costs.py --vehicles 100 --steps 150 --alternate 40 --json
done
run "digest" .venv/bin/python bench/envs.py --digest
