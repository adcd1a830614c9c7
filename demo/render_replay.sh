#!/usr/bin/env bash
# Render a replay of a song to video, two ways:
#
#   bash demo/render_replay.sh MODEL_DIR SONG [OUT_DIR]      (OUT_DIR default: replay)
#
# 1. offline choreography (the whole song known in advance, full Viterbi):
#      l2d synth MODEL_DIR SONG -o OUT_DIR/synth      -> synth.json (figure per bar) + synth.bvh
#      l2d render OUT_DIR/synth.json --audio SONG -o OUT_DIR/synth.mp4
#    (the BVH also opens in Blender; `l2d render` takes --size WxH, --fps, --frames DIR)
# 2. the live path, recorded (beats tracked causally, a figure committed at each bar
#    start, as on stage), as fast as possible:
#      l2d live MODEL_DIR --input SONG --speed 0 --headless --record OUT_DIR/live.mp4 \
#         --stats OUT_DIR/live.json
#    `l2d live --record` writes the picture only; the song is muxed in afterwards with
#    learn2dance.realtime.outputs.video.mux_audio (the same ffmpeg, from imageio-ffmpeg).
# Compare the two figure sequences: synth.json "bars" vs live.json "figures".
set -euo pipefail
if [ $# -lt 2 ] || [ "$1" = "-h" ] || [ "$1" = "--help" ]; then
  awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"
  exit 0
fi
REPO="$(cd "$(dirname "$0")/.." && pwd)"
L2D="${L2D:-$([ -x "$REPO/.venv/bin/l2d" ] && echo "$REPO/.venv/bin/l2d" || echo l2d)}"
command -v "$L2D" >/dev/null || { echo "l2d not found: run bash demo/quickstart.sh (creates .venv) or set L2D=/path/to/l2d" >&2; exit 1; }
PY="${PY:-$([ -x "$REPO/.venv/bin/python" ] && echo "$REPO/.venv/bin/python" || echo python3)}"
MODEL="$1"; SONG="$2"; OUT="${3:-replay}"
mkdir -p "$OUT"
echo "== 1/2 offline: l2d synth + l2d render"
"$L2D" synth "$MODEL" "$SONG" -o "$OUT/synth"
"$L2D" render "$OUT/synth.json" --audio "$SONG" -o "$OUT/synth.mp4"
echo "== 2/2 live path: l2d live --record"
"$L2D" live "$MODEL" --input "$SONG" --speed 0 --headless --record "$OUT/live-picture.mp4" \
  --stats "$OUT/live.json"
"$PY" - "$OUT/live-picture.mp4" "$SONG" "$OUT/live.mp4" <<'PYEOF'
import sys
from learn2dance.realtime.outputs.video import mux_audio
mux_audio(sys.argv[1], sys.argv[2], sys.argv[3])
PYEOF
rm -f "$OUT/live-picture.mp4"
echo "videos: $OUT/synth.mp4 (offline choreography), $OUT/live.mp4 (live path)"
