#!/usr/bin/env bash
# Every experiment, one after another (each sweep uses both cores); finished cells are
# skipped, so a rerun only redraws. Writes results/<name>/, docs/figures/<name>/ and the
# wall time of each into results/runtimes.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
GP_RHC=${GP_RHC:-.venv/bin/gp-rhc}
mkdir -p results
for name in theory_rkhs pendulum pendulum_paper_code misaligned lane_merge cartpole ablations rates; do
  start=$(date +%s)
  "$GP_RHC" sweep "experiments/$name/sweep.toml"
  echo "$name $(( $(date +%s) - start )) s" | tee -a results/runtimes.txt
done
