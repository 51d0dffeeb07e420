#!/usr/bin/env bash
# Regenerate every measured table and figure of the README (about 35 minutes on 2 cores):
# spectral sampling, speed/error bench + Pareto plot, model error vs Monte Carlo, bake closed loop,
# comparison renders of a light and a dark preset, Monte Carlo speed; then splice them into README.md.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
./scripts/bootstrap.sh
B=.venv/bin/multilayer-skin
mkdir -p docs
$B spectral-error > docs/spectral_error.md
$B bench --plot docs/bench_pareto.png --json > docs/bench.json
$B accuracy --photons 2000000 --json > docs/accuracy.json
.venv/bin/python scripts/closed_loop.py > docs/closed_loop.md
.venv/bin/python scripts/closed_loop_eevee.py > docs/closed_loop_eevee.md
.venv/bin/python scripts/eevee_settings_check.py | grep '^|' > docs/eevee_settings.md
for p in fitzpatrick_iii fitzpatrick_vi; do
  tmp=$(mktemp -d)
  $B render --preset "$p" --out "$tmp"
  mkdir -p "docs/render_$p"
  cp "$tmp"/{contact_sheet.png,report.md,metrics.json,profile.png} "docs/render_$p/"
done
tmp=$(mktemp -d)  # the same material in EEVEE beside Cycles and the reference
$B render --preset fitzpatrick_iii --models brdf,multipole,reference,default,eevee --no-edge --out "$tmp"
mkdir -p docs/render_eevee_fitzpatrick_iii
cp "$tmp"/{contact_sheet.png,contact_sheet_closeup.png,contact_sheet_terminator.png,report.md,metrics.json} \
  docs/render_eevee_fitzpatrick_iii/
.venv/bin/python scripts/eevee_lighting_check.py | grep '^BRDF only'  # the README's lighting-only numbers
.venv/bin/python scripts/shot_budget_check.py
.venv/bin/python scripts/skin_tone_swatches.py | grep "^|" > docs/skin_tones.md  # Blender logs its saves on stdout
$B reference --stack tests/data/two_layer_skin.toml --photons 1000000 --r-mm 0.1,0.5,1,2,5 > docs/mc_speed.txt
.venv/bin/python scripts/splice_readme.py
