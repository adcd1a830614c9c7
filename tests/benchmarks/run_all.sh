#!/usr/bin/env bash
# Rerun every benchmark, write its record to tests/benchmarks/results/NAME.json, then
# regenerate docs/results.md and the README's results table from those records.
#
#   bash tests/benchmarks/run_all.sh            # everything (about 1-2 hours on 2 cores)
#   bash tests/benchmarks/run_all.sh quality    # only the numbers that do not depend on load
#   bash tests/benchmarks/run_all.sh timing     # only the timings (run on a quiet machine)
#
# From the repository root, with the project installed in .venv (`bash demo/quickstart.sh`)
# and the data beside the repository in ../shared/data. Corpora and models built on the way
# go to build/bench/ (ignored by git); `python -m tests.benchmarks.results` alone rebuilds
# the docs from the committed records.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=${PY:-.venv/bin/python}
WHAT=${1:-all}
R=tests/benchmarks/results
W=build/bench
DATA=../shared/data
export OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1
l2d() { "$PY" -m learn2dance.realtime.cli.main "$@"; }
bench() { echo "+ python -m tests.benchmarks.$*" >&2; "$PY" -m "tests.benchmarks.$@"; }
mkdir -p "$R" "$W"

# inputs: the demo corpus, the imported ballroom corpora, a Waltz model
[ -d "$W/demo" ] || l2d corpus demo "$W/demo"
for d in W C R; do
    [ -d "$W/ballroom/$d" ] || l2d corpus ballroom "$DATA/ballroom" "$W/ballroom/$d" --dance "$d"
done
[ -f "$W/waltz_model/model.json" ] || l2d train "$W/ballroom/W" -o "$W/waltz_model"
# the demo model of `l2d demo` (8 pieces, seed 0): the live benchmark with the show's outputs
[ -d "$W/demo8" ] || l2d corpus demo "$W/demo8" --pieces 8
[ -f "$W/demo8_model/model.json" ] || l2d train "$W/demo8" -o "$W/demo8_model"

if [ "$WHAT" = all ] || [ "$WHAT" = quality ]; then
    bench bench_democorpus --json "$R/bench_democorpus.json"
    bench eval_ballroom --out "$W/ballroom" --skip-import --dances W,C,R --json "$R/eval_ballroom.json"
    bench eval_motion "$W/demo" --folds 4 --json "$R/eval_motion_demo.json"
    bench eval_motion "$W/ballroom/W" --folds 4 --json "$R/eval_motion_waltz.json"
    for k in 0 1; do
        [ -f "$W/activation/fold$k.npz" ] || "$PY" -m learn2dance.offline.training.beat_activation \
            --hold-out-fold "$k" --out "$W/activation/fold$k.npz"
    done
    bench eval_beats --datasets beats synth --json "$R/eval_beats_small.json"
    bench eval_beats --datasets ballroom excerpts --activation-folds "$W/activation" \
        --json "$R/eval_beats_ballroom.json"
    bench eval_live "$W/demo" --folds 5 --json "$R/eval_live_demo.json"
    for d in W C R; do
        bench eval_live "$W/ballroom/$d" --folds 5 --json "$R/eval_live_$d.json"
    done
    bench pool_live_gaps "$R/eval_live_W.json" "$R/eval_live_C.json" "$R/eval_live_R.json" \
        --json "$R/pool_live_gaps.json"
    bench eval_live_motion "$W/waltz_model" "$DATA/ballroom/music/W/10.mp3" \
        "$DATA/ballroom/music/W/29.mp3" "$DATA"/music_cc/*waltz*.ogg --json "$R/eval_live_motion.json"
fi

if [ "$WHAT" = all ] || [ "$WHAT" = timing ]; then
    bench bench_choreo --json "$R/bench_choreo.json"
    bench bench_beats --json "$R/bench_beats.json"
    bench bench_beats --sr 22050 --json "$R/bench_beats_22k.json"
    bench bench_beats --sr 22050 --tracker old --json "$R/bench_beats_22k_classic.json"
    bench bench_beats --activation flux --json "$R/bench_beats_flux.json"
    bench bench_live "$W/waltz_model" --json "$R/bench_live.json"
    bench bench_live "$W/demo8_model" --per-dance 1 --json "$R/bench_live_demo.json"
    bench bench_outputs --json "$R/bench_outputs.json"
    bench fault_live "$W/waltz_model" --json "$R/fault_live.json"
    bench soak_live "$W/waltz_model" --minutes 10 --tracemalloc --json "$R/soak_live.json"
    bench bench_render --size 1280x720 --frames 600 --json "$R/bench_render.json"
    bench bench_render --size 1280x720 --frames 600 --skeleton cmu --json "$R/bench_render_cmu.json"
    bench bench_render --size 1280x720 --frames 600 --encode "$W/render.mp4" \
        --json "$R/bench_render_encode.json"
    l2d demo --out "$W/l2d-demo" --headless --no-osc --quiet
    bench eval_demo_sync "$W/l2d-demo" --json "$R/eval_demo_sync.json"
fi

"$PY" -m tests.benchmarks.results
