"""``l2d demo``: the Quickstart's first command, from a fresh clone to a dancing avatar.

Steps (each cached under ``--out``, each with progress on stderr):

1. **corpus**: ``l2d corpus demo OUT/corpus`` (the built-in procedural corpus; reused
   while its files are unchanged: a SHA-256 over every file is kept in
   ``OUT/corpus/.l2d-demo.json``);
2. **model**: ``l2d train OUT/corpus -o OUT/model`` (reused while the corpus digest and
   the training options match ``OUT/model/.l2d-demo.json``; ``--rebuild`` retrains);
3. **track**: a *new* procedural piece, not in the training corpus (``l2d corpus demo``
   with another seed, the piece in the model's meter, cut at a bar line after
   ``--seconds``), written as ``OUT/demo_track.wav`` with its ground truth (bar times,
   patterns, the reference choreography) in ``OUT/demo_track.json``;
4. **live**: the live engine (:class:`~.engine.Engine`, the same code as ``l2d live``,
   no look-ahead: each bar's figure is committed when the bar starts) on that track:

   - *window* (a display where glfw opens an OpenGL 3.3 window, or ``--window``): the
     file is replayed paced in real time and played to the default output device (when
     there is one), and the avatar dances in a window; OSC control on 127.0.0.1:9010;
   - *headless* (no display, or ``--headless``): the file is replayed as fast as
     possible (``--realtime`` paces it) through the headless video sink (EGL), which
     writes ``OUT/demo.mp4`` with the track muxed in (video time = audio time).

   Both stream OSC (``/l2d`` namespace) to 127.0.0.1:9000 and VMC to 127.0.0.1:39539
   (``--no-osc`` turns both off) and write ``OUT/timeline.json`` / ``OUT/timeline.txt``
   (one line per bar: what the HUD shows) and ``OUT/stats.json``.

The offline steps run as ``l2d`` subprocesses (the live side never imports the training
stack, ``learn2dance.offline``), and the demo prints those commands so they can be
rerun by hand.

This module is the command (options, the order of the steps, the summary); the steps
live beside it: :mod:`.demo_assets` (corpus, model and track, cached),
:mod:`.demo_show` (the show), :mod:`.demo_timeline` (the timeline against the track's
ground truth), :mod:`.demo_progress` (the progress lines).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

from learn2dance.realtime.choreography.online_decoder import DEFAULT_MODE
from learn2dance.realtime.cli.args import add_command, seed_type
from learn2dance.realtime.cli.demo_assets import (
    TRACK_SEED_OFFSET,
    DemoPlan,
    ensure_corpus,
    ensure_model,
    ensure_track,
)
from learn2dance.realtime.cli.demo_progress import Steps, fmt_bpm, fmt_s
from learn2dance.realtime.cli.demo_show import (
    CONTROL_PORT,
    GL_HINT,
    OSC_PORT,
    VMC_PORT,
    ShowResult,
    run_headless,
    run_window,
    window_available,
)
from learn2dance.realtime.cli.demo_timeline import timeline_quality, timeline_rows, write_timeline
from learn2dance.realtime.errors import L2DError, ParameterError

HELP = "the Quickstart demo: corpus -> model -> a new track -> the live avatar (cached)"

DESCRIPTION = """\
From nothing to a dancing avatar, every step cached under --out (default ./l2d-demo):

  1. corpus   l2d corpus demo OUT/corpus         the built-in procedural corpus
  2. model    l2d train OUT/corpus -o OUT/model  retrained only when the corpus or
                                                 the options change (or --rebuild)
  3. track    OUT/demo_track.wav                 a NEW procedural piece (not in the
                                                 corpus), --seconds long, + ground truth
  4. live     the live engine (as `l2d live`, no look-ahead) dances to the track:
     window   with a display: real-time replay played to the sound card (if any),
              the avatar in a window (keys: F fullscreen, Space pause, Q quit),
              OSC control in on 127.0.0.1:9010 (try demo/osc_control.py)
     headless without one (or --headless): OUT/demo.mp4 with the music
  Both: OSC /l2d -> 127.0.0.1:9000, VMC -> 127.0.0.1:39539 (--no-osc: off),
  OUT/timeline.txt + .json (bar, time, figure: what the HUD shows), OUT/stats.json.

Default run: 8 corpus pieces (~13 min of music), full training (a few minutes on 2
cores, once), a 40 s track. --fast: 2 pieces, small models, a 16 s track at 640x360
(under a minute; for tests and a first look).
"""


#: ``--out`` default (also what :func:`demo_rerun_options` leaves out)
DEFAULT_OUT = "l2d-demo"


def demo_rerun_options(args: argparse.Namespace) -> list[str]:
    """The options of this run that another ``l2d demo`` needs to reuse its corpus, model
    and track (and write beside them): ``--out``, ``--fast``, ``--seed``, ``--pieces``,
    ``--seconds``, ``--mode``, ``--no-osc``, each only when not the default."""
    opts: list[str] = []
    out = getattr(args, "out", DEFAULT_OUT)
    if out is not None and str(out) != DEFAULT_OUT:
        opts += ["--out", str(out)]
    if getattr(args, "fast", False):
        opts.append("--fast")
    if getattr(args, "seed", 0):
        opts += ["--seed", str(args.seed)]
    if getattr(args, "pieces", None) is not None:
        opts += ["--pieces", str(args.pieces)]
    if getattr(args, "seconds", None) is not None:
        opts += ["--seconds", f"{args.seconds:g}"]
    if getattr(args, "mode", DEFAULT_MODE) != DEFAULT_MODE:
        opts += ["--mode", str(args.mode)]
    if getattr(args, "no_osc", False):
        opts.append("--no-osc")
    return opts


def demo_compare_line(args: argparse.Namespace | None) -> str:
    """The "Try next" line that reruns the demo with(out) look-ahead, with this run's
    options (see :func:`demo_rerun_options`) so that it reuses its caches."""
    opts = demo_rerun_options(args) if args is not None else []
    if args is not None and getattr(args, "lookahead", 0):
        cmd = opts + ["--headless"]
        why = "live: each figure chosen before its bar is heard"
    else:
        cmd = opts + ["--lookahead", "4", "--headless"]
        why = "replay: each figure chosen with its bar's music"
    text = shlex.join(["l2d", "demo", *cmd])
    return f"  {text:<37}  # {why} (compare timeline.txt)"


def make_plan(args: argparse.Namespace) -> DemoPlan:
    """The demo's settings from the command line (``--fast`` picks the small ones)."""
    fast = bool(args.fast)
    if args.lookahead < 0:
        raise ParameterError(f"--lookahead must be >= 0 bars, got {args.lookahead}")
    pieces = args.pieces if args.pieces is not None else (2 if fast else 8)
    if pieces < 1:
        raise ParameterError(f"--pieces must be >= 1, got {pieces}")
    seconds = args.seconds if args.seconds is not None else (16.0 if fast else 40.0)
    if not 8.0 <= seconds <= 600.0:
        raise ParameterError(f"--seconds must be 8..600 s, got {seconds}")
    opts: tuple[str, ...] = ("--seed", str(args.seed))
    if fast:
        opts += ("--iter", "3", "--states", "3", "--mix", "1", "--k-max", "4")
    size = (640, 360) if fast else (1280, 720)
    return DemoPlan(
        pieces=int(pieces),
        train_options=opts,
        seconds=float(seconds),
        video_size=size,
        video_fps=30.0,
    )


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "demo",
        help=HELP,
        description=DESCRIPTION,
    )
    p.add_argument(
        "--out",
        default=DEFAULT_OUT,
        metavar="DIR",
        help="where the corpus, model, track and outputs go (default: ./l2d-demo)",
    )
    _add_show_options(p)
    _add_build_options(p)
    from learn2dance.realtime.outputs.avatar_choice import add_avatar_option

    add_avatar_option(p)
    p.set_defaults(func=run)


def _add_show_options(p: argparse.ArgumentParser) -> None:
    """``--window`` / ``--headless``, ``--seconds``, ``--seed``, ``--mode``, ``--lookahead``,
    ``--no-osc``, ``--realtime``: what the show is."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--window",
        action="store_true",
        help="show the avatar in a window (an error with hints if none can open); "
        "default: a window when a display is usable, else headless",
    )
    g.add_argument(
        "--headless", action="store_true", help="no window: write OUT/demo.mp4 (with audio)"
    )
    p.add_argument(
        "--seconds",
        type=float,
        default=None,
        metavar="N",
        help="length of the demo track in seconds, cut at the next bar line "
        "(default: 40; 16 with --fast)",
    )
    p.add_argument(
        "--seed",
        type=seed_type,
        default=0,
        help="seed of the corpus, the training, the decoder and the pose generator; the "
        f"track uses corpus seed {TRACK_SEED_OFFSET}+N (default: 0)",
    )
    p.add_argument(
        "--mode",
        default=DEFAULT_MODE,
        choices=["best", "likely", "exchangeable"],
        help=f"online decoder path (paper Sec. III-B) (default: {DEFAULT_MODE})",
    )
    p.add_argument(
        "--lookahead",
        type=int,
        default=0,
        metavar="N",
        help="bars of the track analysed ahead when a figure is committed, as `l2d live "
        "--lookahead` (replay only; >= the bars of the track = `l2d synth`) (default: 0 = "
        "live: bar t's figure is chosen before bar t is heard)",
    )
    p.add_argument(
        "--no-osc",
        action="store_true",
        help=f"do not stream OSC (/l2d, 127.0.0.1:{OSC_PORT}) and VMC (127.0.0.1:{VMC_PORT})",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="headless: replay at real-time pace (OSC/VMC receivers see a live-rate "
        f"stream; OSC control on 127.0.0.1:{CONTROL_PORT}); default: as fast as possible",
    )


def _add_build_options(p: argparse.ArgumentParser) -> None:
    """``--rebuild``, ``--fast``, ``--pieces``, ``--quiet``: how the cached steps are built
    and how much is said."""
    p.add_argument(
        "--rebuild",
        action="store_true",
        help="rebuild the corpus, retrain the model and remake the track (ignore caches)",
    )
    p.add_argument(
        "--fast",
        action="store_true",
        help="small and quick: 2 corpus pieces, small models (3 iterations, 3 states, "
        "1 mixture), a 16 s track, 640x360 video",
    )
    p.add_argument(
        "--pieces",
        type=int,
        default=None,
        metavar="N",
        help="corpus pieces (default: 8; 2 with --fast; `l2d corpus demo` makes 16)",
    )
    p.add_argument("--quiet", action="store_true", help="only the final summary")


def run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    from learn2dance.realtime.outputs.avatar_choice import set_avatar

    set_avatar(getattr(args, "avatar", "default"))
    plan = make_plan(args)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise L2DError(f"--out {out}: cannot create the directory ({e})") from e
    steps = Steps(4, args.quiet)
    steps.say(f"learn2dance demo -> {out.resolve()}")
    why = ""
    if args.window:  # fail before the slow steps
        ok, why = window_available()
        if not ok:
            raise L2DError(f"--window: {why}\n{GL_HINT}\n(or run `l2d demo --headless`)")

    corpus = ensure_corpus(out, plan, args.seed, args.rebuild, steps)
    model = ensure_model(out, corpus, plan, args.rebuild, steps)
    model_meta = json.loads((model["path"] / "model.json").read_text())
    meter = int(model_meta.get("meter", 4))
    track = ensure_track(out, plan, args.seed, meter, args.rebuild, steps)
    track_wav = out / track["audio"]

    # 4. the show: window or headless
    show, why = pick_show(args, why)
    show, res = live_step(out, model["path"], track_wav, plan, args, steps, show, why)

    # outputs: timeline, stats
    st = res.stats
    video_fps = plan.video_fps if "video" in res.outputs else None
    rows = timeline_rows(res.timeline, float(st["audio_seconds"]), track, video_fps)
    quality = timeline_quality(rows, track)
    pj, pt = write_timeline(
        out,
        rows,
        {"track": str(track_wav), "model": str(model["path"]), "run": run_description(args, show)},
    )
    st["demo"] = {
        "show": show,
        "reason": why,
        "plan": plan_stats(plan),
        "steps_seconds": steps.seconds,
        "total_seconds": round(time.perf_counter() - t_start, 3),
        "cached": {"corpus": corpus["cached"], "model": model["cached"]},
        "train_seconds": model["train_seconds"],
        "track": {k: track[k] for k in ("duration_s", "meter", "tempo_bpm", "source")},
        "timeline_vs_truth": quality,
        "outputs": res.outputs,
        "notes": res.notes,
    }
    stats_p = out / "stats.json"
    from learn2dance.realtime.cli.show_setup import json_default

    stats_p.write_text(json.dumps(st, indent=1, default=json_default) + "\n")
    print_summary(
        out, corpus, model, model_meta, track, res, quality, st, pt, pj, stats_p, show, args
    )
    if show.startswith("headless") and "video" not in res.outputs:
        print(
            "l2d demo: no video was made (see the OpenGL hints above); the timeline, "
            "stats and OSC/VMC stream are there",
            file=sys.stderr,
        )
        return 1
    return 0


def pick_show(args: argparse.Namespace, why: str) -> tuple[str, str]:
    """(``"window"`` or ``"headless"``, why): --window (``why``: the renderer its check
    found), --headless, else a window when one can open here."""
    if args.window:
        return "window", why
    if args.headless:
        return "headless", "--headless"
    ok, why = window_available()
    return ("window" if ok else "headless"), why


def live_step(
    out: Path,
    model_dir: Path,
    track_wav: Path,
    plan: DemoPlan,
    args: argparse.Namespace,
    steps: Steps,
    show: str,
    why: str,
) -> tuple[str, ShowResult]:
    """Step 4: the show in a window (smaller with software OpenGL) or headless; a window
    that fails falls back to headless, unless --window asked for it. Returns (the show
    that ran, its result)."""
    t0 = steps.begin(
        "live",
        f"the live engine dances to {track_wav.name} "
        + (f"in a window ({why})" if show == "window" else f"headless ({why})"),
    )
    res = None
    if show == "window":
        soft = any(k in why.lower() for k in ("llvmpipe", "softpipe", "swrast"))
        size = (960, 540) if soft else (1280, 720)
        if soft:
            steps.say(f"    software OpenGL ({why}): a {size[0]}x{size[1]} window")
        res = run_window(out, model_dir, track_wav, plan, args, steps, size)
        if res.window_failed:
            steps.say(f"    the window failed: {res.window_failed}\n{GL_HINT}")
            if args.window:
                raise L2DError(f"--window: {res.window_failed} (see the hints above)")
            steps.say("    falling back to headless")
            show = "headless (window failed)"
            res = None
    if res is None:
        res = run_headless(out, model_dir, track_wav, plan, args, steps)
    steps.end("live", t0)
    return show, res


def run_description(args: argparse.Namespace, show: str) -> str:
    """The timeline's ``run`` line: mode, seed, show and decoding."""
    return f"mode {args.mode}, seed {args.seed}, {show}, " + (
        f"replay look-ahead {args.lookahead} bars"
        if args.lookahead
        else "live decoding (no look-ahead)"
    )


def plan_stats(plan: DemoPlan) -> dict:
    """The plan as stats.json's ``demo.plan``."""
    return {
        "pieces": plan.pieces,
        "train_options": list(plan.train_options),
        "seconds": plan.seconds,
        "video_size": list(plan.video_size),
        "video_fps": plan.video_fps,
        "pose_fps": plan.pose_fps,
    }


def print_summary(
    out: Path,
    corpus: dict,
    model: dict,
    model_meta: dict,
    track: dict,
    res: ShowResult,
    q: dict,
    st: dict,
    pt: Path,
    pj: Path,
    stats_p: Path,
    show: str,
    args: argparse.Namespace | None = None,
) -> None:
    """Where everything went, how it went, and what to try next (stdout)."""
    d = st["demo"]
    cached = lambda c: "cached" if c else "built"  # noqa: E731
    lines = [
        "",
        f"learn2dance demo: done in {fmt_s(d['total_seconds'])} ({show})",
        f"  corpus    {corpus['path']}  ({cached(corpus['cached'])})",
        f"  model     {model['path']}  {len(model_meta.get('labels', []))} bar units, "
        f"meter {model_meta.get('meter')} ("
        + ("cached" if model["cached"] else f"trained in {fmt_s(model['train_seconds'] or 0)}")
        + ")",
        f"  track     {out / track['audio']}  {track['duration_s']:.1f} s, "
        f"{track['meter']}/4 at {fmt_bpm(track.get('tempo_bpm'))}, {len(track['bars']) - 1} bars "
        "(a new piece, not in the corpus)",
    ]
    if "video" in res.outputs:
        w, h = d["plan"]["video_size"]
        vs = st["sinks"].get("video", {})
        lines.append(
            f"  video     {res.outputs['video']}  {w}x{h}, {d['plan']['video_fps']:g} fps, "
            f"{vs.get('video_frames_written', '?')} frames, with the track's audio"
        )
    if "window" in res.outputs:
        lines.append(f"  window    {res.outputs['window']}")
    be = q.get("bar_start_error_ms", {})
    lines.append(
        f"  timeline  {pt}  (+ {pj.name}): {q['shown_bars']} bars = {q['decoded_bars']} "
        f"decoded + {q['hold_bars']} hold (before beat lock); {q['true_bars']} true bars"
    )
    if be:
        lines.append(
            f"            bar starts vs true downbeats: median {be['median']:.0f} ms, "
            f"p90 {be['p90']:.0f} ms; figure fits the bar's pattern: "
            f"{100 * q['figure_fits_pattern']:.0f} % of decoded bars"
        )
    rtf = st.get("realtime_factor") or 0.0
    bm = st.get("block_ms", {})
    lines.append(
        f"  stats     {stats_p}  {st['audio_seconds']:.1f} s audio in {st['wall_seconds']:.1f} s "
        f"(realtime factor {rtf:.3f}{', video rendering included' if 'video' in res.outputs else ''}"
        f"), block p99 {bm.get('p99', 0):.2f} ms, {st['pose_frames']} pose frames"
    )
    for k in ("osc", "vmc"):
        if k in res.outputs:
            n = st["sinks"].get(k, {}).get("messages", "?")
            lines.append(f"  {k:<9} {res.outputs[k]}, {n} bundles sent")
    for n in res.notes:
        lines.append(f"  note      {n}")
    m, tw = model["path"], out / track["audio"]
    lines += [
        "",
        "Try next:",
        f"  l2d live {m} --input {tw} --speed 1 --play --window     # watch it live, with sound",
        f"  l2d live {m} --input default --window --osc 127.0.0.1:{OSC_PORT} "
        f"--vmc 127.0.0.1:{VMC_PORT}   # dance to your sound card",
        f"  l2d live {m} --input {tw} --speed 1 --play --window --control {CONTROL_PORT}"
        f"   # then: python demo/osc_control.py --port {CONTROL_PORT} figure F03",
        demo_compare_line(args),
        f"  l2d synth {m} YOUR_SONG.wav -o out/song --video out/song.mp4   # choreograph your music",
        "  bash demo/train_your_corpus.sh YOUR_CORPUS_DIR                # train on your own corpus",
        "  bash demo/live_soundcard.sh --help   |   demo/vmc_vseeface_unity.md   |   docs/demo.md",
    ]
    print("\n".join(lines))
