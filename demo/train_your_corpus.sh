#!/usr/bin/env bash
# Train learn2dance on YOUR dance corpus, evaluate it, and try it on a song.
#
#   bash demo/train_your_corpus.sh CORPUS_DIR [MODEL_DIR] [SONG]
#
# CORPUS_DIR is a corpus in the learn2dance format (docs/corpus-format.md): per piece
# the music, the meter, the bar times, one figure label per bar and the motion capture.
# Build one from your takes, one piece at a time (BVH + music + labels, see
# `l2d corpus bvh --help` for the label file):
#   l2d corpus bvh take1.bvh take1.wav take1_labels.txt CORPUS_DIR --meter 3
# or try the steps on the built-in corpus:  l2d corpus demo CORPUS_DIR --pieces 8
#
# Steps (each is one real command; copy them to change options):
#   1. l2d corpus check CORPUS_DIR          validate; names the file + field of any problem
#   2. l2d train CORPUS_DIR -o MODEL_DIR    the four models (H^m, X, F, H^d); see --help
#   3. l2d eval CORPUS_DIR --folds 3 --json MODEL_DIR/eval.json --plots MODEL_DIR/plots
#                                           cross-validated figure-level results (APS,
#                                           the paper's Table I), by pieces
#   4. with SONG: l2d synth MODEL_DIR SONG -o MODEL_DIR/song --video MODEL_DIR/song.mp4
#      then go live: bash demo/live_soundcard.sh (MODEL=MODEL_DIR)
#
# MODEL_DIR defaults to CORPUS_DIR-model. FOLDS=N changes the number of folds (each
# piece is held out once; needs >= 2 pieces). Env L2D: the l2d command (default: the
# repo's .venv/bin/l2d if present, else l2d on PATH).
set -euo pipefail
if [ $# -lt 1 ] || [ "$1" = "-h" ] || [ "$1" = "--help" ]; then
  awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"
  exit 0
fi
REPO="$(cd "$(dirname "$0")/.." && pwd)"
L2D="${L2D:-$([ -x "$REPO/.venv/bin/l2d" ] && echo "$REPO/.venv/bin/l2d" || echo l2d)}"
command -v "$L2D" >/dev/null || { echo "l2d not found: run bash demo/quickstart.sh (creates .venv) or set L2D=/path/to/l2d" >&2; exit 1; }
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
CORPUS="$1"
MODEL="${2:-${CORPUS%/}-model}"
SONG="${3:-}"
FOLDS="${FOLDS:-3}"

echo "== 1/4 check $CORPUS"
"$L2D" corpus check "$CORPUS"
echo "== 2/4 train -> $MODEL"
"$L2D" train "$CORPUS" -o "$MODEL"
echo "== 3/4 evaluate ($FOLDS-fold cross-validation by pieces)"
"$L2D" eval "$CORPUS" --folds "$FOLDS" --json "$MODEL/eval.json" --plots "$MODEL/plots"
if [ -n "$SONG" ]; then
  echo "== 4/4 synthesize a dance for $SONG"
  "$L2D" synth "$MODEL" "$SONG" -o "$MODEL/song" --video "$MODEL/song.mp4"
  echo "video: $MODEL/song.mp4"
else
  echo "== 4/4 (no SONG given) try: $L2D synth $MODEL SONG.wav -o $MODEL/song --video $MODEL/song.mp4"
fi
echo "model: $MODEL   results: $MODEL/eval.json, $MODEL/plots/"
echo "live:  $L2D live $MODEL --input default --window"
