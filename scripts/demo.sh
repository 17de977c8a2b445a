#!/usr/bin/env bash
# The main job on the bundled sample data, in a fresh store: import -> calibrate -> report.
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p out
export LABTOOL_DB=out/demo.db
rm -f out/demo.db out/demo.db-wal out/demo.db-shm
L=.venv/bin/labtool

echo "== import the sample data (paper 3N mixes, a trial series and a plant's production, synthetic logs; FHWA PITC real curves)"
$L import sample_data/paper-3N sample_data/design-3N50/trials.xlsx sample_data/fhwa-pitc/Data.xlsx sample_data/production-9.5
echo
echo "== %Gmm at Nini, Ndes and the final gyration"
$L specimens
echo
echo "== calibrate the hybrid model on the real FHWA curves"
# The paper-3N logs are synthetic (log-linear, not made by the physics): held out, a
# calibration that includes them does worse than the mean-curve baseline, and the tool
# refuses to activate it. The demo calibrates on the real curves only.
# Its report ends with the held-out skill: the model against the log-linear and
# mean-curve baselines, each mix predicted by a calibration on the others.
$L calibrate --quiet --mix 20RAP --mix 40RAP-B --mix 40RAP-P
echo
echo "== the synthetic trial series 3N50D: design binder content at 4 % air voids"
$L design 3N50D
echo
echo "== sheets"
$L report 20RAP -o out/ --force
$L report 3N50 -o out/ --force
$L report --design 3N50D -o out/ --force
echo
echo "Sheets written: out/20RAP.pdf (FHWA, real curves: the headline), out/3N50.pdf (paper mix,"
echo "SYNTHETIC logs: a layout example, not validation), out/3N50D.pdf (design sheet of the"
echo "SYNTHETIC trial series). The model's held-out error on real mixes: docs/validation.md."
echo "Store: out/demo.db (labtool --db out/demo.db ...)."
