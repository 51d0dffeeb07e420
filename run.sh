#!/usr/bin/env bash
# The main job: set up .venv if needed, then run the default job.
# Usage: ./run.sh [OUT_DIR [extra render options]]   (default OUT_DIR: out/)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
"$root/scripts/bootstrap.sh"
out="${1:-$root/out}"
mkdir -p "$out"
# Default job: comparison renders of the default skin preset (BRDF, dipole bake, multipole bake,
# path-traced layered reference, Blender's default Random Walk (Skin)) with metrics and a report.
shift || true
"$root/.venv/bin/multilayer-skin" render --preset fitzpatrick_iii --out "$out" "$@"
echo "see $out/report.md and $out/contact_sheet.png" >&2
