#!/usr/bin/env bash
# Full-size runs of the paper's Simulations 1-4 (issue 13), one worker on one thread; resumable:
# rerun this script and each sweep completes only what is missing.
cd /work/paper-runs
PY=/work/main/.venv/bin/python
for sim in sim2 sim4 sim3; do
  $PY -m riceomm sweep $sim --out /work/paper-runs/$sim-dt0.004 --dt 0.004 --workers 1 --threads-per-run 1 \
      --replicates 3 --no-progress >> /work/paper-runs/$sim.log 2>&1
done
$PY -m riceomm sweep sim1 --out /work/paper-runs/sim1-dt0.001 --dt 0.001 --workers 1 --threads-per-run 1 \
    --replicates 3 --no-progress >> /work/paper-runs/sim1.log 2>&1
