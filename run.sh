#!/usr/bin/env bash
# The main job: set up .venv if needed, then run the default job.
# Usage: ./run.sh [OUT_DIR]   (default OUT_DIR: out/)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
"$root/scripts/bootstrap.sh"
out="${1:-$root/out}"
mkdir -p "$out"
# Until the render job exists (issue: headless comparison renders) the main
# job prints and saves the RGB profile table of the default skin preset.
"$root/.venv/bin/multilayer-skin" profile --preset fitzpatrick_iii | tee "$out/profile.txt"
"$root/.venv/bin/multilayer-skin" profile --preset fitzpatrick_iii --spectral --json > "$out/profile.json"
echo "wrote $out/profile.txt and $out/profile.json" >&2
