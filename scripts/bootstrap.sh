#!/usr/bin/env bash
# Create .venv (if missing or out of date) with the pinned requirements and
# install this project into it (editable). Safe to run repeatedly. pip's own
# output goes to .venv/bootstrap.log and is shown only when a step fails.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
py="${PYTHON:-python3}"
stamp=".venv/.requirements.sha256"
log=".venv/bootstrap.log"
want="$(cat requirements.txt pyproject.toml | sha256sum | cut -d' ' -f1)"
step() {  # step "what" cmd…: run quietly into the log, show the log if it fails
  echo "[bootstrap] $1" >&2
  shift
  if ! "$@" >>"$log" 2>&1; then
    echo "[bootstrap] failed: $*; the last lines of $log:" >&2
    tail -n 40 "$log" >&2
    exit 1
  fi
}
if [ ! -x .venv/bin/python ]; then
  echo "[bootstrap] creating .venv with $($py --version 2>&1)" >&2
  "$py" -m venv .venv
fi
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  : >"$log"
  step "upgrading pip" .venv/bin/python -m pip install --upgrade pip
  step "installing pinned requirements (first run downloads bpy, ~400 MB)" \
    .venv/bin/python -m pip install -r requirements.txt
  step "installing multilayer_skin (editable)" .venv/bin/python -m pip install --no-deps -e .
  echo "$want" > "$stamp"
  echo "[bootstrap] done (log: $log)" >&2
fi
