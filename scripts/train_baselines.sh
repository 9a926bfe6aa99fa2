#!/usr/bin/env bash
# Sequential SB3 baseline training at a budget this 2-core machine affords (shared with model training).
set -e
export OMP_NUM_THREADS=1
for spec in "sac 20000" "td3 15000" "sac-her 15000" "ppo 50000"; do
  set -- $spec
  tradyn baselines train --algo $1 --timesteps $2 --seed 0 --out runs/baselines --checkpoint-every 5000 --quiet
done
