#!/usr/bin/env bash
# Every 10 minutes, archive the finished runs of every sweep folder under /work/paper-runs
# (run_all.sh's names: NAME-sSEED) into runs/NAME-sSEED.csv.gz, so a machine's end loses at most
# the runs in progress; and parks each sweep's resumable state in parked/NAME-sSEED (commit it: the
# next machine's run_all.sh resumes from there). Stops when run_all.sh's process group is gone ($1: its PGID).
set -u
PY=/work/main/.venv/bin/python
HERE=/work/main/benchmarks/results/paper-figures
while kill -0 -- -$1 2>/dev/null; do
  sleep 600
  for d in /work/paper-runs/*-s[0-9]*/; do
    n=$(basename $d)
    case $n in sim4*) p=compression_rate ;; sim3*) p=free_volume ;; sim2*) p=epsilon ;; *) p=K ;; esac
    [ -f $d/catalog.sqlite ] && $PY /work/main/analysis/sweep_figure.py $d --param $p --out /tmp/arch-$n \
        --archive $HERE/runs/$n.csv.gz >> /work/paper-runs/archive.log 2>&1
    [ -f $d/catalog.sqlite ] && [ ! -f $d/ARCHIVED ] && $PY -m riceomm park $d --to $HERE/parked/$n >> /work/paper-runs/archive.log 2>&1
  done
done
