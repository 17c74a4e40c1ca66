#!/bin/bash
cd "$(dirname "$0")/../../../.."   # the repository root
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 NUMBA_NUM_THREADS=1
P="--dim 200 --n-init 200 --budget 10000 --batch 100 --duo-steps 400,200"
R=docs/results/duo_learning
run() { obj=$1; m=$2; s=$3; f=$R/${obj}_200_${m}${s}
  date; echo start $f
  .venv/bin/python -m benchmarks.duo_learning --objective $obj $P --seeds $s --methods $m --json $f.json > $f.log 2>&1
  echo rc=$? $f; }
run ackley_dibo dibo 0
run ackley_dibo dibo 1
run rastrigin_dibo duo 1
date; echo done
