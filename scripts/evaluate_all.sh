#!/usr/bin/env bash
# After training: evaluations that fill docs/ (run from the repo root).
set -x
export OMP_NUM_THREADS=1
PLANNING_FLAGS="$*"
mkdir -p results
( tradyn evaluate planning --out results/planning --threads 1 --quiet $PLANNING_FLAGS > results/planning.log 2>&1 ) &
(
  tradyn evaluate prediction --out results/prediction --threads 1 > results/prediction.log 2>&1
  python benchmarks/bench_presets.py --tasks 2 --bf16 > results/presets.log 2>&1
  tradyn evaluate noise --action 0.1 --observation 0.05 --map 0.1 --finetune-steps 300 --n-train 2000 --n-val 300 --tasks 30 --out results/noise --threads 1 --quiet > results/noise.log 2>&1
) &
wait
