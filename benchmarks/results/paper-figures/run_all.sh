#!/usr/bin/env bash
# Full-size runs of the paper's Simulations 1-4 (issue 13). A sweep resumes within a machine's life;
# finished runs outlive it only once archived into runs/*.csv.gz (analysis/sweep_figure.py --archive),
# so archive after every sweep. Done so far: sim2 (Fig. 9), sim3 (Fig. 10, runs/sim3-dt0.004.csv.gz),
# sim4 seed 1 at rates >= 0.001 (runs/sim4-dt0.004-seed1.csv.gz, if present).
set -u
R=/work/paper-runs
mkdir -p $R
PY=/work/main/.venv/bin/python
HERE=/work/main/benchmarks/results/paper-figures
# Simulation 4, seeds 2 and 3 (seed 1 archived), each archived as runs/sim4-dt0.004-seed$s.csv.gz
# (a rerun overwrites a partial archive of the same seed), then the slowest rate
for s in 2 3; do
  $PY -m riceomm sweep $HERE/sim4-fast.toml --out $R/sim4-s$s-dt0.004 --dt 0.004 --workers 2 --threads-per-run 1 --seed $s --no-progress >> $R/sim4.log 2>&1
  $PY /work/main/analysis/sweep_figure.py $R/sim4-s$s-dt0.004 --param compression_rate --log-x --out /tmp/sim4-s$s \
      --archive $HERE/runs/sim4-dt0.004-seed$s.csv.gz >> $R/sim4.log 2>&1
done
# Simulation 1: soft grains at dt 0.004, hard ones at dt 0.001
$PY -m riceomm sweep $HERE/sim1-soft.toml --out $R/sim1-soft-dt0.004 --dt 0.004 --workers 2 --threads-per-run 1 --replicates 3 --no-progress >> $R/sim1.log 2>&1
$PY -m riceomm sweep $HERE/sim1-hard.toml --out $R/sim1-hard-dt0.001 --dt 0.001 --workers 2 --threads-per-run 1 --replicates 3 --no-progress >> $R/sim1.log 2>&1
