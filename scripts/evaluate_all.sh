#!/usr/bin/env bash
# The evaluations behind docs/results.md, at the budget the session that ran them had (2 cores).
# Run from the repository root; SB3 agents are read from runs/baselines (scripts/train_baselines.sh).
set -x
export OMP_NUM_THREADS=2
mkdir -p results
# Planning: two processes with one thread each share results/planning, then one call summarises.
OMP_NUM_THREADS=1 tradyn evaluate planning --out results/planning --threads 1 --bf16 --quiet --variants=+T+C,+T-C \
  > results/planning-a.log 2>&1 &
OMP_NUM_THREADS=1 tradyn evaluate planning --out results/planning --threads 1 --bf16 --quiet --variants=-T+C,-T-C,oracle \
  > results/planning-b.log 2>&1 &
wait
tradyn evaluate planning --out results/planning --threads 2 --bf16 --quiet > results/planning.log 2>&1
# The 15-minute target: one variant alone on the idle machine (same results, task by task).
tradyn evaluate planning --out results/planning-alone --threads 2 --bf16 --quiet --variants=+T+C > results/planning-alone.log 2>&1
# The shipped ensemble, +T+C beside the oracle (docs/results.md, "Ensemble of three lookup models").
tradyn evaluate planning --ensemble --out results/planning-ensemble --threads 2 --bf16 --quiet --variants=+T+C,oracle \
  > results/planning-ensemble.log 2>&1
tradyn evaluate prediction --out results/prediction --threads 2 > results/prediction.log 2>&1
tradyn evaluate noise --action 0.1 --observation 0.05 --map 0.1 --bf16 --finetune-steps 250 --param-weight 1000 --n-train 2000 --n-val 300 \
  --tasks 30 --out results/noise --threads 1 --quiet > results/noise.log 2>&1
tradyn baselines evaluate --agents-dir runs/baselines --episodes 10 --out results/baselines --write-docs --threads 2 \
  > results/baselines.log 2>&1
python benchmarks/bench_presets.py --tasks 150 --dynamics oracle > results/presets_oracle.log 2>&1
python benchmarks/bench_presets.py --tasks 3 --bf16 > results/presets.log 2>&1
tradyn benchmark training --write-docs > results/benchmark_training.log 2>&1
tradyn benchmark planning --write docs/performance.md > results/benchmark_planning.log 2>&1
python scripts/write_results.py
