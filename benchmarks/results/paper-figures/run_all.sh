#!/usr/bin/env bash
# Full-size runs of the paper's Simulations 1-4 (issue 13). A sweep resumes within a machine's life;
# finished runs outlive it only once archived into runs/*.csv.gz (analysis/sweep_figure.py --archive)
# and committed, so every sweep is archived when it ends and `archive_loop.sh` archives the
# finished runs of the unfinished ones every 10 minutes and parks every sweep's resumable state
# (`python -m riceomm park`: checkpoints, frames, packings; no trajectories) in parked/NAME-sSEED,
# which the next machine unparks, once committed, so a run longer than a working period goes on. Archives of one seed per sweep, so that
# a figure combines them (--archive a,b,c) and a rerun of a seed overwrites only its own file.
# A sweep whose archive already holds every point of its TOML is skipped (a new machine starts
# with an empty /work/paper-runs); a partial archive (a blow-up, a machine's end) is rerun.
# Runs are deterministic (one seed, one run, at any thread count) on one CPU kind only: the seed-1
# Fig. 8 runs redone on 2026-12-17 on an AMD EPYC VM differ from the Intel Xeon ones of 2026-12-16
# from strain 0 on (other SIMD rounding, then chaos): another packing realisation, not the same run.
set -u
R=/work/paper-runs
mkdir -p $R
PY=/work/main/.venv/bin/python
HERE=/work/main/benchmarks/results/paper-figures
archived() {  # archived TOML NAME: the archive holds a run for every value of the TOML's sweep
  $PY - "$HERE/$1" "$HERE/runs/$2.csv.gz" <<'PYEOF'
import sys, tomllib, pathlib, pandas as pd
toml, arch = sys.argv[1:]
if not pathlib.Path(arch).exists():
    sys.exit(1)
sweep = tomllib.load(open(toml, "rb"))["sweep"]
values = [v for k, v in sweep.items() if k != "mode"][0]
got = set(pd.read_csv(arch)["value"].round(9))
sys.exit(0 if all(round(float(v), 9) in got for v in values) else 1)
PYEOF
}
sweep() {  # sweep TOML NAME DT SEED PARAM [sweep_figure options]; SEED may carry a letter (1b: seed 1,
  # its own folder and archive, for the points a partial archive lacks); BONDS=constraints in the
  # environment runs the rigid-bond reference
  local toml=$1 name=$2 dt=$3 s=$4 param=$5; shift 5
  local seed=${s%%[a-z]*}
  if archived $toml $name-s$s; then echo "$name-s$s: archived, skipped" >> $R/$name.log; rm -rf $HERE/parked/$name-s$s; return; fi
  # a sweep parked on an earlier machine (archive_loop.sh: checkpoints, frames, packings) resumes from there
  if [ -d $HERE/parked/$name-s$s ]; then $PY -m riceomm unpark $HERE/parked/$name-s$s --to $R/$name-s$s >> $R/$name.log 2>&1; fi
  $PY -m riceomm sweep $HERE/$toml --out $R/$name-s$s --dt $dt --workers 2 --threads-per-run 1 --seed $seed --bonds ${BONDS:-harmonic} --no-progress >> $R/$name.log 2>&1
  $PY /work/main/analysis/sweep_figure.py $R/$name-s$s --param $param "$@" --out /tmp/$name-s$s \
      --archive $HERE/runs/$name-s$s.csv.gz >> $R/$name.log 2>&1
  if archived $toml $name-s$s; then  # done: the archive holds it all (archive_loop.sh parks it no more)
    touch $R/$name-s$s/ARCHIVED; rm -rf $HERE/parked/$name-s$s
  fi
}
# Simulation 1 (Fig. 8): K <= 200 at dt 0.004 (seed 3 archived as s3 (K = 10, 50) and s3b (the rest))
for s in 1 2; do sweep sim1-soft.toml sim1-soft-dt0.004 0.004 $s K; done
# K = 500 and 1000 at dt 0.001, three packings; then the same at dt 0.004 (the hard grains' time
# step at full size; K = 1000 seed 1 blows up at dt 0.004, strain 0.77, deterministically)
for s in 1 2 3; do sweep sim1-hard.toml sim1-hard-dt0.001 0.001 $s K; done
for s in 2 3; do sweep sim1-hard.toml sim1-hard-dt0.004 0.004 $s K; done
# Simulation 4 without 0.0005/tau, fastest first (Fig. 11), three packings
for s in 1 2 3; do sweep sim4-fast.toml sim4-dt0.004 0.004 $s compression_rate --log-x; done
# dt 0.002 for the hard grains (after the dt 0.004 blow-up)
for s in 1 2 3; do sweep sim1-hard.toml sim1-hard-dt0.002 0.002 $s K; done
# Simulations 2 and 3 (Figs. 9, 10) again, seed by seed: their per-run frames of 2026-12-16 were
# never committed (the figures, curves and summaries were)
for s in 1 2 3; do sweep ../../../protocols/sim2.toml sim2-dt0.004 0.004 $s epsilon; done
# (seed 1's machine ended with 0.20, 0.30, 0.40 archived as s1; the other three as s1b)
sweep sim3-s1-rest.toml sim3-dt0.004 0.004 1b free_volume
# Simulation 3's seeds 2 and 3 first: each of its runs ends within a working period, while a
# constrained run (below: 25 steps/s, 322 000 steps) outlasts one and a machine's end loses it
for s in 2 3; do sweep ../../../protocols/sim3.toml sim3-dt0.004 0.004 $s free_volume; done
# Simulation 4 at 0.0005/tau (Fig. 11's missing point): one run per seed, two seeds side by side;
# parked every 10 minutes, so each run goes on over working periods (1.5-2 h per run on one core)
sweep sim4-slow.toml sim4-slow-dt0.004 0.004 1 compression_rate --log-x &
sweep sim4-slow.toml sim4-slow-dt0.004 0.004 2 compression_rate --log-x
wait
sweep sim4-slow.toml sim4-slow-dt0.004 0.004 3 compression_rate --log-x
# Simulation 1 with the design card's rigid bonds (constraints) at dt 0.001, every K, one packing:
# the reference the stiff-bond default is checked against over the whole K range (issue 13)
BONDS=constraints sweep sim1-constrained.toml sim1-constrained-dt0.001 0.001 1 K
