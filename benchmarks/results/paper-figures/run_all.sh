#!/usr/bin/env bash
# Full-size runs of the paper's Simulations 1-4 (issue 13). A sweep resumes within a machine's life;
# finished runs outlive it only once archived into runs/*.csv.gz (analysis/sweep_figure.py --archive)
# and committed, so every sweep is archived when it ends and `archive_loop.sh` archives the
# finished runs of the unfinished ones every 10 minutes. Archives of one seed per sweep, so that
# a figure combines them (--archive a,b,c) and a rerun of a seed overwrites only its own file.
# Runs are deterministic (one seed, one run, at any thread count) on one CPU kind only: the seed-1
# Fig. 8 runs redone on 2026-12-17 on an AMD EPYC VM differ from the Intel Xeon ones of 2026-12-16
# from strain 0 on (other SIMD rounding, then chaos): another packing realisation, not the same run.
set -u
R=/work/paper-runs
mkdir -p $R
PY=/work/main/.venv/bin/python
HERE=/work/main/benchmarks/results/paper-figures
sweep() {  # sweep TOML NAME DT SEED PARAM [sweep_figure options]
  local toml=$1 name=$2 dt=$3 s=$4 param=$5; shift 5
  $PY -m riceomm sweep $HERE/$toml --out $R/$name-s$s --dt $dt --workers 2 --threads-per-run 1 --seed $s --no-progress >> $R/$name.log 2>&1
  $PY /work/main/analysis/sweep_figure.py $R/$name-s$s --param $param "$@" --out /tmp/$name-s$s \
      --archive $HERE/runs/$name-s$s.csv.gz >> $R/$name.log 2>&1
}
# Simulation 1, K <= 200 at dt 0.004 (Fig. 8), three packings. Seeds 1-2 and seed 3 at K = 10, 50
# are archived (runs/sim1-soft-dt0.004-s1,-s2,-s3.csv.gz); a new machine runs seed 3's rest as "s3b"
# (same seed, the K values not yet archived), so the archived runs are kept, not overwritten
# (all of seed 3 is archived since 2026-12-20: the block is skipped while runs/sim1-soft-dt0.004-s3b.csv.gz holds it)
if [ -f $HERE/runs/sim1-soft-dt0.004-s3b.csv.gz ] && [ "$(zcat $HERE/runs/sim1-soft-dt0.004-s3b.csv.gz | wc -l)" -ge 1616 ]; then
  echo "sim1-soft: seeds 1-3 archived" >> $R/sim1-soft-dt0.004.log
elif [ "${RESUME_ONLY:-1}" = 1 ]; then
  sed 's/^K = \[10, 50, 100, 125, 150, 175, 200\]/K = [100, 125, 150, 175, 200]/' $HERE/sim1-soft.toml > $R/sim1-soft-rest.toml
  grep -q '^K = \[100, 125' $R/sim1-soft-rest.toml || { echo "sim1-soft-rest: sweep line not found" >&2; exit 1; }
  $PY -m riceomm sweep $R/sim1-soft-rest.toml --out $R/sim1-soft-dt0.004-s3b --dt 0.004 --workers 2 --threads-per-run 1 --seed 3 --no-progress >> $R/sim1-soft-dt0.004.log 2>&1
  $PY /work/main/analysis/sweep_figure.py $R/sim1-soft-dt0.004-s3b --param K --out /tmp/sim1-s3b \
      --archive $HERE/runs/sim1-soft-dt0.004-s3b.csv.gz >> $R/sim1-soft-dt0.004.log 2>&1
else
  for s in 1 2 3; do sweep sim1-soft.toml sim1-soft-dt0.004 0.004 $s K; done
fi
# Simulation 1, K = 500 and 1000 at dt 0.001 (Fig. 8), three packings; then the same at dt 0.004,
# the hard grains' time-step equivalence at full size (analysis/sweep_figure.py on both)
for s in 1 2 3; do sweep sim1-hard.toml sim1-hard-dt0.001 0.001 $s K; done
for s in 1 2 3; do sweep sim1-hard.toml sim1-hard-dt0.004 0.004 $s K; done
# Simulation 4 without 0.0005/tau, fastest first (Fig. 11), three packings: the figure first
for s in 1 2 3; do sweep sim4-fast.toml sim4-dt0.004 0.004 $s compression_rate --log-x; done
# K = 1000 blew up at dt 0.004 (seed 1, strain 0.77, deterministic on resume; 2026-12-20): dt 0.002
for s in 1 2 3; do sweep sim1-hard.toml sim1-hard-dt0.002 0.002 $s K; done
