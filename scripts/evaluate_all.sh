#!/usr/bin/env bash
# Every evaluation behind docs/results.md, in order of importance (about 45 minutes on 2 cores).
# Run from the repository root; SB3 agents are read from runs/baselines (scripts/train_baselines.sh).
set -x
export OMP_NUM_THREADS=2
mkdir -p results
tradyn evaluate planning --out results/planning --threads 2 --quiet > results/planning.log 2>&1
tradyn evaluate prediction --out results/prediction --threads 2 > results/prediction.log 2>&1
tradyn baselines evaluate --agents-dir runs/baselines --episodes 20 --out-json results/baselines.json --threads 2 \
  > results/baselines.log 2>&1
python benchmarks/bench_presets.py --tasks 2 > results/presets.log 2>&1
tradyn benchmark --write docs/performance.md > results/benchmark.log 2>&1
python benchmarks/bench_env.py > results/bench_env.log 2>&1
# run separately, in parallel with the planning evaluation:
# tradyn evaluate noise --action 0.1 --observation 0.05 --map 0.1 --finetune-steps 250 --n-train 2000 --n-val 300 --tasks 15 --out results/noise --threads 1
