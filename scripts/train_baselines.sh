#!/usr/bin/env bash
# SB3 baselines at the budgets this 2-core machine afforded beside model training and evaluation.
set -e
export OMP_NUM_THREADS=1
for spec in "sac 20000" "td3 10000" "sac-her 10000" "ppo 30000"; do
  set -- $spec
  tradyn baselines train --algo $1 --timesteps $2 --seed 0 --out runs/baselines --checkpoint-every 5000 --quiet
done
