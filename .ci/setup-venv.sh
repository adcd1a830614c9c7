#!/usr/bin/env bash
# Create ./.venv (if missing) and install learn2dance into it, editable, with the extras
# named in $1 (default: test; e.g. "all", "dev", "train,eval"; "" = the base show install).
# Safe to run again: it only installs what changed.
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1-test}"
PY="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv with $($PY --version)"
  "$PY" -m venv .venv
fi
stamp=".venv/.l2d-installed-${extras:-base}"
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  spec="."; [ -n "$extras" ] && spec=".[$extras]"
  echo "[setup] installing learn2dance${extras:+[$extras]} into .venv (first run: a few minutes)"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e "$spec"
  touch "$stamp"
fi
