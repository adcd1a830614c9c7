#!/usr/bin/env bash
# Go live from a sound card: the avatar dances in a window to what the input hears,
# and the show streams OSC (/l2d namespace) and VMC (VSeeFace, Unity EVMC4U, Warudo).
#
#   bash demo/live_soundcard.sh --list          # list the audio devices (index, name)
#   bash demo/live_soundcard.sh [DEVICE]        # DEVICE: index or part of its name
#                                               # (default: the system's default input)
# Settings (environment variables, defaults in brackets):
#   MODEL    model directory from `l2d train` or `l2d demo`     [l2d-demo/model]
#   OSC      /l2d receiver HOST:PORT (TouchDesigner, Max ...)    [127.0.0.1:9000]
#   VMC      VMC receiver HOST:PORT (demo/vmc_vseeface_unity.md) [127.0.0.1:39539]
#   CONTROL  UDP port for OSC control in (demo/osc_control.py)   [9010]
#   MODE     best | likely | exchangeable                        [best]
#   WINDOW   --window, or --headless for OSC/VMC only            [--window]
#   STATS    where the run statistics go (JSON)                  [live-stats.json]
# Stop with Q / Esc in the window, Ctrl-C here, or `python demo/osc_control.py stop`.
#
# Dance to what this computer plays (PulseAudio/PipeWire loopback): record the monitor
# of your output, e.g.  PULSE_SOURCE=$(pactl get-default-sink).monitor \
#   bash demo/live_soundcard.sh pulse
# The model's sample rate (22050 Hz) is asked of the device; PortAudio/PulseAudio
# resample. No sound card? Replay a file instead:
#   l2d live MODEL --input song.wav --speed 1 --play --window
set -euo pipefail
case "${1:-}" in
  -h|--help) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
esac
REPO="$(cd "$(dirname "$0")/.." && pwd)"
L2D="${L2D:-$([ -x "$REPO/.venv/bin/l2d" ] && echo "$REPO/.venv/bin/l2d" || echo l2d)}"
command -v "$L2D" >/dev/null || { echo "l2d not found: run bash demo/quickstart.sh (creates .venv) or set L2D=/path/to/l2d" >&2; exit 1; }
PY="${PY:-$([ -x "$REPO/.venv/bin/python" ] && echo "$REPO/.venv/bin/python" || echo python3)}"
if [ "${1:-}" = "--list" ]; then
  "$PY" -m sounddevice   # '>' marks the default input, '<' the default output
  exit 0
fi
DEVICE="${1:-default}"
MODEL="${MODEL:-l2d-demo/model}"
if [ ! -f "$MODEL/model.json" ]; then
  echo "no model at $MODEL: run \`bash demo/quickstart.sh\` (writes l2d-demo/model) or set MODEL=" >&2
  exit 1
fi
echo "input devices ('>' = default input):"
"$PY" -m sounddevice | grep -v ' 0 in' || true
exec "$L2D" live "$MODEL" --input "$DEVICE" "${WINDOW:---window}" \
  --mode "${MODE:-best}" --control "${CONTROL:-9010}" \
  --osc "${OSC:-127.0.0.1:9000}" --vmc "${VMC:-127.0.0.1:39539}" \
  --stats "${STATS:-live-stats.json}"
