#!/usr/bin/env bash
# The evaluations behind docs/results.md, on the held-out test split (seed 0). Run from the
# repository root. Models: the shipped ones, or files given as
#   LOOKUP_MODELS="runs/recipe-tradyn-seed0/model.safetensors ..." NO_LOOKUP_MODELS="..." bash scripts/evaluate_all.sh
# (e.g. made by `tradyn train --recipe tradyn --seed S --out runs/recipe-tradyn-seedS`).
# Planning and the noise study are resumable: rerun after a stop. Sized for a 2-core CPU. The
# model-free table of docs/benchmarks.md comes from its own sweep (docs/benchmarks.md).
set -ex
export OMP_NUM_THREADS=2
mkdir -p results
MODELS=()
[ -n "${LOOKUP_MODELS:-}" ] && MODELS+=(--lookup-models $LOOKUP_MODELS)
[ -n "${NO_LOOKUP_MODELS:-}" ] && MODELS+=(--no-lookup-models $NO_LOOKUP_MODELS)
# Commit, date, machine and the models' identities, for the provenance line of every table.
python scripts/write_results.py --record "${MODELS[@]}"
# Planning: two processes with one thread each share results/planning, then one call summarises.
OMP_NUM_THREADS=1 tradyn evaluate planning "${MODELS[@]}" --split test --seed 0 --out results/planning --threads 1 --bf16 --quiet \
  --variants=+T+C,+T-C > results/planning-a.log 2>&1 &
OMP_NUM_THREADS=1 tradyn evaluate planning "${MODELS[@]}" --split test --seed 0 --out results/planning --threads 1 --bf16 --quiet \
  --variants=-T+C,-T-C,oracle > results/planning-b.log 2>&1 &
wait
tradyn evaluate planning "${MODELS[@]}" --split test --seed 0 --out results/planning --threads 2 --bf16 --quiet > results/planning.log 2>&1
# The paper cost against the env's return as the planning cost, both under the terminal reward.
for COST in paper reward; do
  tradyn evaluate planning "${MODELS[@]}" --split test --seed 0 --out results/costs/$COST --threads 2 --bf16 --quiet \
    --variants=+T+C,oracle --cost $COST --reward-mode terminal > results/costs-$COST.log 2>&1
done
tradyn evaluate prediction "${MODELS[@]}" --split test --seed 0 --out results/prediction --threads 2 > results/prediction.log 2>&1
tradyn evaluate noise --split test --seed 0 --action 0.1 --observation 0.05 --map 0.1 --bf16 --finetune-steps 250 \
  --param-weight 1000 --n-train 2000 --n-val 300 --tasks 30 --out results/noise --threads 1 --quiet > results/noise.log 2>&1
# Diagnostics of the models on the tuning split and on validation data (logs only, no tables).
[ -f data/tradyn-data.npz ] || tradyn generate-data --out data/tradyn-data.npz --seed 0 --quiet
tradyn diagnose context --data data/tradyn-data.npz ${LOOKUP_MODELS:-tradyn} ${NO_LOOKUP_MODELS:-tradyn-no-lookup} \
  > results/diagnose-context.log 2>&1
tradyn diagnose validation data/tradyn-data.npz ${LOOKUP_MODELS:-tradyn} ${NO_LOOKUP_MODELS:-tradyn-no-lookup} \
  > results/diagnose-validation.log 2>&1
# Write sections of docs/performance.md.
python benchmarks/bench_presets.py --split test --seed 0 --tasks 150 --dynamics oracle > results/presets_oracle.log 2>&1
python benchmarks/bench_presets.py --split test --seed 0 --tasks 6 --bf16 > results/presets.log 2>&1
tradyn benchmark planning --write-docs > results/benchmark_planning.log 2>&1
python scripts/write_results.py
