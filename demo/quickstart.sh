#!/usr/bin/env bash
# Quickstart, first command: set up .venv (first run only), then run `l2d demo`:
# build the procedural demo corpus, train a model (both cached), and dance to a demo
# track - in a window when a display is available, else headless to an mp4 + OSC/VMC.
# Extra arguments are passed to `l2d demo` (try: bash demo/quickstart.sh --help).
set -euo pipefail
cd "$(dirname "$0")/.."
# "all": every command, the tests and linters (the demo trains its model; a show machine
# needs only `pip install .`)
bash .ci/setup-venv.sh all
exec .venv/bin/l2d demo "$@"
