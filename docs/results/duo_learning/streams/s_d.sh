#!/bin/bash
# issue 14: DUO's Ackley-200 seed 0 at the current rank `local` preset (DiBO protocol), idle priority
cd "$(dirname "$0")/../../../.."   # the repository root
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 NUMBA_NUM_THREADS=1
P="--dim 200 --n-init 200 --budget 10000 --batch 100 --duo-steps 400,200"
R=docs/results/duo_learning
f=$R/ackley_dibo_200_duo0
date; echo start $f
.venv/bin/python -m benchmarks.duo_learning --objective ackley_dibo $P --seeds 0 --methods duo --json $f.json > $f.log 2>&1
echo rc=$? $f
date; echo done
