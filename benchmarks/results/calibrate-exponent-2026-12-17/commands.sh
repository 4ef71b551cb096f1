set -e
PY=/work/main/.venv/bin/python
$PY -m riceomm synth --effect MoistureHardness --strength 1 --param n=4 --conditions water_ratio=1.2,1.25,1.3,1.35,1.4,1.45,1.5,1.55,1.6 --targets modulus --seeds 1 --sd-scale 0.2 --workers 0 --out data
$PY -m riceomm calibrate --file data/measurements.csv --no-paper --seeds 1 --effects MoistureHardness --workers 0 --out cal-strength
$PY -m riceomm calibrate --file data/measurements.csv --no-paper --seeds 1 --effects MoistureHardness --fit MoistureHardness.n=0.5:8 --workers 0 --out cal-strength-n
cp -r cal-strength cal-strength-then-n
