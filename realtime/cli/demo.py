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
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from learn2dance.realtime.cli.args import SEED_MAX, seed_type
from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo, PoseFrame, ShowInfo, Sink
from learn2dance.realtime.errors import L2DError, ParameterError

#: bump when a cached step's output format changes (invalidates every cache)
DEMO_CACHE_VERSION = 1
STAMP = ".l2d-demo.json"
OSC_PORT = 9000
VMC_PORT = 39539
CONTROL_PORT = 9010
#: the demo track comes from ``l2d corpus demo --seed TRACK_SEED_OFFSET + seed``
TRACK_SEED_OFFSET = 1000

GL_HINT = """\
Troubleshooting OpenGL:
  - headless rendering uses EGL (Mesa llvmpipe works without a GPU). Debian/Ubuntu:
      sudo apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgles2
    check it with:
      python -c "import moderngl; print(moderngl.create_context(standalone=True, backend='egl').info['GL_RENDERER'])"
  - the window needs an X11 or Wayland display with OpenGL 3.3 (over ssh without X
    forwarding use --headless; a virtual display: xvfb-run -a l2d demo --window);
  - a broken GPU driver: try LIBGL_ALWAYS_SOFTWARE=1 l2d demo ..."""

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


# ============================================================================ settings


@dataclass(frozen=True)
class DemoPlan:
    """What a demo run builds. Times in seconds, sizes in pixels."""

    pieces: int
    train_options: tuple[str, ...]
    seconds: float
    video_size: tuple[int, int]
    video_fps: float
    pose_fps: float = 60.0
    sample_rate: int = 22050
    block: int = 512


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
    if getattr(args, "mode", "best") != "best":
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


# ============================================================================ progress


class Steps:
    """Step lines on stderr (``[demo] 2/4 model ...``) and their wall times (s)."""

    def __init__(self, total: int, quiet: bool = False) -> None:
        self.total, self.quiet = total, quiet
        self.seconds: dict[str, float] = {}
        self._t0 = time.perf_counter()
        self._i = 0

    def say(self, msg: str) -> None:
        if not self.quiet:
            print(f"[demo] {msg}", file=sys.stderr, flush=True)

    def begin(self, name: str, what: str) -> float:
        self._i += 1
        self.say(f"{self._i}/{self.total} {name}: {what}")
        return time.perf_counter()

    def end(self, name: str, t0: float, what: str = "") -> None:
        dt = time.perf_counter() - t0
        self.seconds[name] = round(dt, 3)
        self.say(f"    {name} {what + ' ' if what else ''}({fmt_s(dt)})")

    def elapsed(self) -> float:
        return time.perf_counter() - self._t0


def fmt_s(s: float) -> str:
    """``83.2`` -> ``'1 min 23 s'``; ``4.21`` -> ``'4.2 s'``."""
    if s < 60:
        return f"{s:.1f} s"
    m, r = divmod(int(round(s)), 60)
    return f"{m} min {r:02d} s"


def fmt_bpm(tempo: list[float] | None) -> str:
    """``[120.2, 120.2]`` -> ``'120 BPM'``; ``[124, 122]`` -> ``'124->122 BPM'``."""
    if not tempo:
        return "? BPM"
    a, b = float(tempo[0]), float(tempo[-1])
    return f"{a:.0f} BPM" if abs(a - b) < 0.5 else f"{a:.0f}->{b:.0f} BPM"


class LiveProgress:
    """Progress over seconds of audio: a tqdm bar on a terminal, else a line every 5 s."""

    def __init__(self, total_s: float, desc: str, quiet: bool = False) -> None:
        self.total = float(total_s)
        self.quiet = quiet
        self._bar = None
        self._last_line = time.perf_counter()
        if not quiet and sys.stderr.isatty() and shutil.get_terminal_size().columns >= 40:
            from tqdm import tqdm

            self._bar = tqdm(
                total=round(self.total, 1),
                desc=desc,
                unit="s",
                file=sys.stderr,
                mininterval=0.5,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s audio "
                "[{elapsed}<{remaining}]{postfix}",
            )

    def update(self, t_s: float, figure: str = "") -> None:
        t = min(float(t_s), self.total)
        if self.quiet:
            return
        if self._bar is not None:
            if figure:
                self._bar.set_postfix_str(figure, refresh=False)
            self._bar.n = min(round(t, 2), self._bar.total)
            self._bar.update(0)  # redraws at most every mininterval
        elif time.perf_counter() - self._last_line >= 5.0:
            self._last_line = time.perf_counter()
            print(
                f"[demo]     live {t:6.1f} / {self.total:.1f} s audio  figure {figure}",
                file=sys.stderr,
                flush=True,
            )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.n = self._bar.total
            self._bar.refresh()
            self._bar.close()
            self._bar = None


# ============================================================================ caching


def tree_digest(root: str | Path, exclude: tuple[str, ...] = (STAMP,)) -> str:
    """SHA-256 (hex) over every file under ``root`` (relative path + bytes), sorted;
    names in ``exclude`` are skipped. A missing directory gives ``''``."""
    root = Path(root)
    if not root.is_dir():
        return ""
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if not p.is_file() or p.name in exclude:
            continue
        h.update(str(p.relative_to(root)).encode() + b"\0")
        with p.open("rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        h.update(b"\0")
    return h.hexdigest()


def read_stamp(d: Path) -> dict[str, Any] | None:
    """The cache stamp of a step's directory, or None when absent or unreadable."""
    try:
        return json.loads((d / STAMP).read_text())
    except (OSError, ValueError):
        return None


def write_stamp(d: Path, stamp: dict[str, Any]) -> None:
    (d / STAMP).write_text(json.dumps(stamp, indent=1, sort_keys=True) + "\n")


def l2d_subprocess(argv: list[str], steps: Steps, *, quiet_stdout: bool = False) -> None:
    """Run ``l2d ARGV`` (this interpreter, ``-m learn2dance.realtime.cli.main``); its progress
    lines go straight to stderr. Raises L2DError when it fails."""
    steps.say("    $ l2d " + " ".join(argv))
    env = dict(os.environ)
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    cmd = [sys.executable, "-m", "learn2dance.realtime.cli.main", *argv]
    quiet = steps.quiet
    r = subprocess.run(
        cmd,
        env=env,
        stdout=subprocess.DEVNULL if (quiet_stdout or quiet) else None,
        stderr=subprocess.PIPE if quiet else None,
        text=True,
        check=False,
    )
    if r.returncode != 0:
        if quiet and r.stderr:
            print(r.stderr[-4000:], file=sys.stderr)
        raise L2DError(f"`l2d {' '.join(argv)}` failed (exit code {r.returncode}); see above")


def ensure_corpus(out: Path, plan: DemoPlan, seed: int, rebuild: bool, steps: Steps) -> dict:
    """Build (or reuse) ``out/corpus``; returns ``{"path", "digest", "cached"}``."""
    d = out / "corpus"
    want = {
        "version": DEMO_CACHE_VERSION,
        "seed": seed,
        "pieces": plan.pieces,
        "sample_rate": plan.sample_rate,
    }
    t0 = steps.begin("corpus", f"the built-in procedural corpus ({plan.pieces} pieces) in {d}")
    st = read_stamp(d)
    if not rebuild and st and all(st.get(k) == v for k, v in want.items()):
        digest = tree_digest(d)
        if digest and digest == st.get("digest"):
            steps.end("corpus", t0, "unchanged: reused")
            return {"path": d, "digest": digest, "cached": True}
        steps.say("    the cached corpus changed on disk: rebuilding it")
    if d.exists():
        shutil.rmtree(d)
    l2d_subprocess(
        [
            "corpus",
            "demo",
            str(d),
            "--seed",
            str(seed),
            "--pieces",
            str(plan.pieces),
            "--sample-rate",
            str(plan.sample_rate),
        ],
        steps,
    )
    l2d_subprocess(["corpus", "check", str(d)], steps, quiet_stdout=True)
    digest = tree_digest(d)
    write_stamp(d, {**want, "digest": digest})
    steps.end("corpus", t0, "built and checked")
    return {"path": d, "digest": digest, "cached": False}


def ensure_model(
    out: Path, corpus: dict, plan: DemoPlan, rebuild: bool, steps: Steps
) -> dict[str, Any]:
    """Train (or reuse) ``out/model``; returns ``{"path", "cached", "train_seconds"}``."""
    d = out / "model"
    want = {
        "version": DEMO_CACHE_VERSION,
        "corpus_digest": corpus["digest"],
        "options": list(plan.train_options),
    }
    t0 = steps.begin("model", f"train the four models on {corpus['path']} -> {d}")
    st = read_stamp(d)
    if not rebuild and st and all(st.get(k) == v for k, v in want.items()) and _model_loads(d):
        steps.end("model", t0, f"up to date (trained in {fmt_s(st.get('seconds', 0))}): reused")
        return {"path": d, "cached": True, "train_seconds": st.get("seconds")}
    if d.exists():
        shutil.rmtree(d)
    steps.say(
        "    training: features, exchangeable groups, measure models, figure models "
        "(the slow part; once)"
    )
    t1 = time.perf_counter()
    l2d_subprocess(["train", str(corpus["path"]), "-o", str(d), *plan.train_options], steps)
    secs = round(time.perf_counter() - t1, 1)
    write_stamp(d, {**want, "seconds": secs})
    steps.end("model", t0, "trained")
    return {"path": d, "cached": False, "train_seconds": secs}


def _model_loads(d: Path) -> bool:
    try:
        from learn2dance.realtime.choreography.model import DanceModel

        DanceModel.load(d)
        return True
    except Exception:  # noqa: BLE001 - any problem means: retrain
        return False


# ============================================================================ demo track


def unit_labels(figures: list[dict]) -> list[str]:
    """Per-bar unit labels of a piece.json ``figures`` list (``F11`` of 2 bars ->
    ``F11#1/2``, ``F11#2/2``; the corpus format's bar units)."""
    out: list[str] = []
    for f in figures:
        n = int(f.get("bars", 1))
        out += [f["label"]] if n == 1 else [f"{f['label']}#{k + 1}/{n}" for k in range(n)]
    return out


def ensure_track(
    out: Path, plan: DemoPlan, seed: int, meter: int, rebuild: bool, steps: Steps
) -> dict[str, Any]:
    """Make (or reuse) ``out/demo_track.wav`` + ``out/demo_track.json``: a procedural
    piece from ``l2d corpus demo --seed TRACK_SEED_OFFSET + seed`` (so not one of the
    training pieces) in ``meter``, cut at the first bar line at or after ``plan.seconds``
    (plus a 1 s fade-out). Returns the track's JSON (ground truth included)."""
    import soundfile as sf

    from learn2dance.realtime.audio.files import load_audio

    wav, meta_p = out / "demo_track.wav", out / "demo_track.json"
    tseed = (TRACK_SEED_OFFSET + seed) % (SEED_MAX + 1)  # stays a valid --seed
    want = {
        "version": DEMO_CACHE_VERSION,
        "seed": tseed,
        "meter": meter,
        "seconds": plan.seconds,
        "sample_rate": plan.sample_rate,
    }
    t0 = steps.begin("track", f"a new {meter}/4 piece of ~{plan.seconds:g} s -> {wav}")
    if not rebuild and wav.is_file() and meta_p.is_file():
        try:
            meta = json.loads(meta_p.read_text())
            ok = all(meta.get("params", {}).get(k) == v for k, v in want.items())
        except ValueError:
            ok = False
        if ok:
            steps.end("track", t0, "unchanged: reused")
            return meta
    src = out / "track-src"
    if src.exists():
        shutil.rmtree(src)
    # two pieces: the demo generator makes at least one of each meter
    l2d_subprocess(
        [
            "corpus",
            "demo",
            str(src),
            "--seed",
            str(tseed),
            "--pieces",
            "2",
            "--sample-rate",
            str(plan.sample_rate),
        ],
        steps,
        quiet_stdout=True,
    )
    corpus_json = json.loads((src / "corpus.json").read_text())
    pieces = [json.loads(p.read_text()) for p in sorted(src.glob("pieces/*/piece.json"))]
    if not pieces:
        raise L2DError(f"{src}: `l2d corpus demo` wrote no pieces")
    piece = next((p for p in pieces if int(p["meter"]) == meter), pieces[0])
    y, sr = load_audio(src / "pieces" / piece["id"] / piece["audio"]["file"])
    bars = np.asarray(piece["bars"], float)
    units = unit_labels(piece["figures"])
    patterns = list(piece.get("source", {}).get("bar_patterns", []))
    # cut at a bar line: the smallest number of whole bars reaching --seconds
    n_bars = len(bars) - 1
    k = int(np.searchsorted(bars, plan.seconds - 1e-9))
    k = int(np.clip(k, min(4, n_bars), n_bars))
    end_s = float(bars[k])
    tail_s = 1.0
    n = min(len(y), int(round((end_s + tail_s) * sr)))
    y = y[:n].copy()
    fade = np.linspace(1.0, 0.0, int(round(0.8 * sr)), dtype=np.float32)
    a = max(0, int(round(end_s * sr)))
    seg = y[a : a + fade.size]
    seg *= fade[: seg.size]
    y[a + fade.size :] = 0.0
    sf.write(str(wav), np.round(y * 32767).astype(np.int16), sr, subtype="PCM_16", format="WAV")
    gt = corpus_json.get("ground_truth", {})
    pf = gt.get("pattern_figures", {})
    tempo = piece.get("source", {}).get("tempo_bpm")
    meta = {
        "params": want,
        "audio": wav.name,
        "sample_rate": int(sr),
        "duration_s": n / sr,
        "meter": int(piece["meter"]),
        "tempo_bpm": tempo,
        "source": f"l2d corpus demo --seed {tseed} --pieces 2, piece {piece['id']} "
        f"(the training corpus uses --seed {seed}: this piece is not in it), first {k} bars",
        "bars": [round(float(b), 6) for b in bars[: k + 1]],
        "reference_figures": units[:k],
        "bar_patterns": patterns[:k],
        "pattern_figures": {p: pf.get(p, []) for p in dict.fromkeys(patterns[:k])},
    }
    meta_p.write_text(json.dumps(meta, indent=1) + "\n")
    shutil.rmtree(src, ignore_errors=True)
    steps.end("track", t0, f"{meta['duration_s']:.1f} s, {k} bars in {meter}/4 at {fmt_bpm(tempo)}")
    return meta


# ============================================================================ sinks


class TimelineSink(Sink):
    """Records what the HUD shows: every bar the engine announces (committed figure or
    hold), the beats, and for each bar the pose frames stamped inside it."""

    name = "timeline"

    def __init__(self) -> None:
        self.bars: list[dict[str, Any]] = []
        self.beats: list[tuple[float, int]] = []
        self.frames = 0
        self.frame_labels_ok = 0
        self.frame_labels_bad = 0
        self.meter = 4
        self._cur = ""

    def start(self, info: ShowInfo) -> None:
        self.meter = int(info.meter)

    def on_beat(self, beat: BeatInfo) -> None:
        if len(self.beats) < 100_000:
            self.beats.append((round(float(beat.t), 4), int(beat.position)))

    def on_bar(self, bar: BarInfo) -> None:
        self._cur = bar.label
        if len(self.bars) < 100_000:
            self.bars.append(
                {
                    "bar": int(bar.index),
                    "t": round(float(bar.t), 4),
                    "label": bar.label,
                    "hold": bool(bar.extra.get("hold", False)),
                    "tempo_bpm": round(float(bar.tempo_bpm), 2),
                }
            )

    def on_frame(self, frame: PoseFrame) -> None:
        self.frames += 1
        if frame.label == self._cur:
            self.frame_labels_ok += 1
        else:
            self.frame_labels_bad += 1

    def stats(self) -> dict:
        return {
            "timeline_bars": len(self.bars),
            "timeline_frames": self.frames,
            "timeline_frame_label_mismatches": self.frame_labels_bad,
        }


def timeline_rows(
    sink: TimelineSink, audio_s: float, track: dict, video_fps: float | None
) -> list[dict[str, Any]]:
    """One row per shown bar: start/end (s), figure, hold, the video frames it spans, and
    the nearest true bar of the track (its reference figure, pattern, start error)."""
    true = np.asarray(track.get("bars", []), float)
    ref = track.get("reference_figures", [])
    pats = track.get("bar_patterns", [])
    rows = []
    for i, b in enumerate(sink.bars):
        end = sink.bars[i + 1]["t"] if i + 1 < len(sink.bars) else audio_s
        row: dict[str, Any] = {
            "bar": b["bar"],
            "hud_bar": b["bar"] + 1,
            "start_s": b["t"],
            "end_s": round(float(end), 4),
            "figure": b["label"],
            "hold": b["hold"],
            "tempo_bpm": b["tempo_bpm"],
        }
        if video_fps:
            row["video_frames"] = [int(np.ceil(b["t"] * video_fps)), int(np.ceil(end * video_fps))]
        if true.size > 1 and not b["hold"]:
            j = int(np.argmin(np.abs(true[:-1] - b["t"])))
            half = 0.5 * float(true[j + 1] - true[j])
            if abs(b["t"] - float(true[j])) > half:  # e.g. the tail after the last bar
                rows.append(row)
                continue
            row["true_bar"] = j
            row["true_start_error_ms"] = round((b["t"] - float(true[j])) * 1e3, 1)
            if j < len(ref):
                row["reference_figure"] = ref[j]
            if j < len(pats):
                row["pattern"] = pats[j]
        rows.append(row)
    return rows


def base_figure(unit: str) -> str:
    """``'F11#2/2'`` -> ``'F11'``."""
    return unit.split("#", 1)[0]


def timeline_quality(rows: list[dict], track: dict) -> dict[str, Any]:
    """How the shown bars line up with the track's ground truth.

    ``bar_start_error_ms`` (median / p90 / max of |shown bar start - nearest true
    downbeat|, decoded bars only), ``true_bars_matched`` (true bars with a shown bar
    starting within 100 ms), ``figure_fits_pattern`` (fraction of decoded bars whose
    figure is one the corpus grammar dances to that bar's pattern),
    ``figure_equals_reference`` (fraction equal to the reference choreography's unit).
    """
    dec = [r for r in rows if not r["hold"] and "true_start_error_ms" in r]
    true = track.get("bars", [])
    n_true = max(0, len(true) - 1)
    out: dict[str, Any] = {
        "true_bars": n_true,
        "shown_bars": len(rows),
        "decoded_bars": len([r for r in rows if not r["hold"]]),
        "hold_bars": len([r for r in rows if r["hold"]]),
    }
    if not dec:
        return out
    err = np.abs([r["true_start_error_ms"] for r in dec])
    pf = track.get("pattern_figures", {})
    fits = [base_figure(r["figure"]) in pf.get(r.get("pattern", ""), []) for r in dec]
    eq = [r["figure"] == r.get("reference_figure") for r in dec]
    matched = {r["true_bar"] for r in dec if abs(r["true_start_error_ms"]) <= 100}
    out.update(
        {
            "bar_start_error_ms": {
                "median": round(float(np.median(err)), 1),
                "p90": round(float(np.percentile(err, 90)), 1),
                "max": round(float(err.max()), 1),
            },
            "true_bars_matched_100ms": len(matched),
            "figure_fits_pattern": round(float(np.mean(fits)), 3),
            "figure_equals_reference": round(float(np.mean(eq)), 3),
        }
    )
    return out


def write_timeline(out: Path, rows: list[dict], meta: dict[str, Any]) -> tuple[Path, Path]:
    """``out/timeline.json`` (meta + rows) and the readable ``out/timeline.txt``."""
    pj, pt = out / "timeline.json", out / "timeline.txt"
    pj.write_text(json.dumps({**meta, "bars": rows}, indent=1) + "\n")
    lines = [
        f"# learn2dance demo timeline: {meta.get('track')} ({meta.get('run')})",
        "# one line per bar as the HUD shows it ('bar N' and 'NOW figure'); 'hold' = the hold",
        "# figure while the beat tracker has no lock yet. video frames: the frames of demo.mp4",
        "# inside the bar (frame k shows audio time k / fps). truth: the nearest true bar of",
        "# the track (0-based), its reference figure and pattern, and how far the tracked",
        "# bar start is from the true downbeat (ms).",
        f"# {'bar':>4} {'start_s':>8} {'end_s':>8}  {'figure':<10} {'video frames':<13} truth",
    ]
    for r in rows:
        vf = r.get("video_frames")
        vfs = f"{vf[0]}-{max(vf[0], vf[1] - 1)}" if vf else "-"
        fig = r["figure"] + (" (hold)" if r["hold"] else "")
        truth = ""
        if "true_bar" in r:
            truth = (
                f"bar {r['true_bar']:>3} {r.get('reference_figure', '?'):<8} "
                f"{r.get('pattern', '?'):<3} {r['true_start_error_ms']:+7.1f} ms"
            )
        lines.append(
            f"  {r['hud_bar']:>4} {r['start_s']:8.3f} {r['end_s']:8.3f}  {fig:<10} {vfs:<13} {truth}"
        )
    pt.write_text("\n".join(lines) + "\n")
    return pj, pt


# ============================================================================ devices


def window_available() -> tuple[bool, str]:
    """Can glfw open an OpenGL 3.3 window here? Probed in a subprocess (a broken driver
    cannot take the demo down). Returns (ok, renderer name or the reason)."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False, "no DISPLAY / WAYLAND_DISPLAY set"
    code = (
        "from learn2dance.realtime.outputs.render import WindowBackend\n"
        "b = WindowBackend((64, 64), visible=False)\n"
        "print(b.ctx.info.get('GL_RENDERER', '?'))\n"
        "b.close()\n"
    )
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    except subprocess.TimeoutExpired:
        return False, "opening a test window timed out (30 s)"
    if r.returncode != 0:
        last = (r.stderr.strip().splitlines() or ["unknown error"])[-1]
        return False, f"glfw could not open an OpenGL 3.3 window: {last}"
    return True, (r.stdout.strip().splitlines() or ["?"])[-1]


def headless_gl() -> tuple[bool, str]:
    """Can we create a headless EGL context? (ok, renderer name or the error)."""
    try:
        from learn2dance.realtime.outputs.render import HeadlessBackend

        b = HeadlessBackend((64, 64))
        name = b.ctx.info.get("GL_RENDERER", "?")
        b.close()
        return True, str(name)
    except Exception as e:  # noqa: BLE001 - reported with a hint
        return False, str(e)


def output_device() -> tuple[bool, str]:
    """Is there a default audio output device? (ok, its name or the reason)."""
    try:
        import sounddevice as sd

        d = sd.query_devices(kind="output")
        return True, str(d["name"])
    except Exception as e:  # noqa: BLE001 - PortAudio missing, no device ...
        return False, str(e).strip() or type(e).__name__


@dataclass
class ShowResult:
    stats: dict
    timeline: TimelineSink
    outputs: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    window_failed: str | None = None


def _net_sinks(no_osc: bool) -> tuple[list[Sink], dict[str, str]]:
    if no_osc:
        return [], {}
    from learn2dance.realtime.outputs.osc import OscSink
    from learn2dance.realtime.outputs.vmc import VmcSink

    return (
        [OscSink([f"127.0.0.1:{OSC_PORT}"]), VmcSink([f"127.0.0.1:{VMC_PORT}"])],
        {
            "osc": f"/l2d namespace -> 127.0.0.1:{OSC_PORT} (UDP)",
            "vmc": f"VMC -> 127.0.0.1:{VMC_PORT} (UDP)",
        },
    )


def run_show(
    model_dir: Path,
    track: Path,
    sinks: list[Sink],
    *,
    mode: str,
    seed: int,
    plan: DemoPlan,
    speed: float,
    play: bool,
    control: bool,
    quiet: bool,
    desc: str,
    watch: Any = None,
    lookahead: int = 0,
) -> tuple[dict, list[str]]:
    """Run the live engine on ``track`` with ``sinks``; returns (stats, notes).

    ``watch(engine) -> str | None`` is called after each block; a string stops the show
    (the reason goes to the notes)."""
    from learn2dance.realtime.audio.sources import FileSource
    from learn2dance.realtime.engine.engine import Engine, EngineConfig, LiveModel

    notes: list[str] = []
    model = LiveModel.from_dir(model_dir)
    cfg = EngineConfig(mode=mode, seed=seed, fps=plan.pose_fps, lookahead=lookahead)
    if play:
        # replay paced by the sound card that plays it (callback output, device clock)
        src: Any = FileSource(
            track, sample_rate=model.sample_rate, block_size=plan.block, speed=1.0, play=True
        )
    else:
        src = FileSource(track, sample_rate=model.sample_rate, block_size=plan.block, speed=speed)
    eng = Engine(model, sinks, cfg, block_size=plan.block)
    ctl = None
    if control:
        from learn2dance.realtime.control.server import ControlServer

        try:
            ctl = ControlServer(eng.submit, "127.0.0.1", CONTROL_PORT)
            h, p = ctl.start()
            notes.append(f"OSC control listened on {h}:{p}")
        except Exception as e:  # noqa: BLE001 - the port may be taken: dance anyway
            ctl = None
            notes.append(f"OSC control not started (127.0.0.1:{CONTROL_PORT}: {e})")
    prog = LiveProgress(src.duration_s, desc, quiet)
    state = {"stop": None}

    def cb(e: Any) -> None:
        t = e.st.audio_samples / e.sr
        bar = getattr(e, "_bar", None)
        prog.update(t, bar.label if bar is not None else "")
        if watch is not None and state["stop"] is None:
            why = watch(e)
            if why:
                state["stop"] = why
                e.submit("stop")

    try:
        st = eng.run(src, progress=cb)
    except KeyboardInterrupt:
        eng.finish()
        st = eng.stats()
        st["interrupted"] = True
        notes.append("interrupted (Ctrl-C)")
    except BaseException:
        eng.finish()  # close the window / video / sockets before reporting
        raise
    finally:
        prog.close()
        if ctl is not None:
            cs = ctl.stats()
            ctl.stop()
    if ctl is not None:
        st["control_server"] = cs
        st["control_messages"]["rejected"] += cs.get("rejected", 0)
    if state["stop"]:
        notes.append(str(state["stop"]))
        st["stopped_because"] = state["stop"]
    st["input"] = str(track)
    st["model"] = str(model_dir)
    st["source_speed"] = speed
    return st, notes


def run_headless(
    out: Path,
    model_dir: Path,
    track: Path,
    plan: DemoPlan,
    args: argparse.Namespace,
    steps: Steps,
) -> ShowResult:
    """Headless show: live engine -> video sink (OUT/demo.mp4 with audio) + OSC/VMC."""
    timeline = TimelineSink()
    sinks: list[Sink] = [timeline]
    outputs: dict[str, str] = {}
    notes: list[str] = []
    ok, gl = headless_gl()
    video = None
    mp4 = out / "demo.mp4"
    if mp4.exists():
        mp4.unlink()  # never leave an old video next to a new timeline
    if ok:
        from learn2dance.realtime.outputs.video import VideoSink

        video = VideoSink(
            mp4, size=plan.video_size, fps=plan.video_fps, audio=track, threaded=False
        )
        sinks.append(video)
        steps.say(f"    headless OpenGL: {gl}")
    else:
        notes.append(f"NO VIDEO: headless OpenGL (EGL) failed: {gl}")
        steps.say(f"    headless OpenGL (EGL) failed: {gl}\n{GL_HINT}")
        steps.say("    going on without the video (timeline, stats, OSC/VMC still written)")
    net, net_out = _net_sinks(args.no_osc)
    sinks += net
    outputs.update(net_out)
    speed = 1.0 if args.realtime else 0.0
    st, n2 = run_show(
        model_dir,
        track,
        sinks,
        mode=args.mode,
        seed=args.seed,
        plan=plan,
        speed=speed,
        play=False,
        control=bool(args.realtime),
        quiet=args.quiet,
        desc="live+video" if video else "live",
        lookahead=args.lookahead,
    )
    notes += n2
    if video is not None:
        vs = video.stats()
        if vs.get("video_error") or not mp4.is_file():
            notes.append(f"NO VIDEO: the video sink failed: {vs.get('video_error')}")
        else:
            outputs["video"] = str(mp4)
    return ShowResult(st, timeline, outputs, notes)


def run_window(
    out: Path,
    model_dir: Path,
    track: Path,
    plan: DemoPlan,
    args: argparse.Namespace,
    steps: Steps,
    size: tuple[int, int] = (1280, 720),
) -> ShowResult:
    """Window show: real-time replay (played to the output device when there is one)
    -> avatar window + OSC/VMC, OSC control in on 127.0.0.1:9010."""
    from learn2dance.realtime.errors import AudioError
    from learn2dance.realtime.outputs.render import AvatarSink

    notes: list[str] = []
    has_out, dev = output_device()
    if has_out:
        steps.say(f"    playing the track on the audio output: {dev}")
    else:
        notes.append(f"no audio output device ({dev}): the replay is paced in real time, silent")
        steps.say(
            f"    no audio output device ({dev}): the replay stays paced in real time "
            "but you will not hear it"
        )

    def show(play: bool) -> tuple[dict, list[str], TimelineSink, AvatarSink, dict]:
        timeline, avatar = TimelineSink(), AvatarSink(size)
        net, outputs = _net_sinks(args.no_osc)

        def watch(e: Any) -> str | None:
            s = avatar.stats()
            if s.get("avatar_error"):
                return f"window failed: {s['avatar_error']}"
            if avatar.quit_requested:
                return "window closed (Q / Esc)"
            return None

        st, n2 = run_show(
            model_dir,
            track,
            [timeline, avatar, *net],
            mode=args.mode,
            seed=args.seed,
            plan=plan,
            speed=1.0,
            play=play,
            control=True,
            quiet=args.quiet,
            desc="live (window)",
            watch=watch,
            lookahead=args.lookahead,
        )
        return st, n2, timeline, avatar, outputs

    try:
        st, n2, timeline, avatar, outputs = show(has_out)
    except AudioError as e:
        if not has_out:
            raise
        notes.append(f"audio output failed ({e}): replayed silently, paced in real time")
        steps.say(f"    audio output failed ({e}): replaying silently, paced in real time")
        st, n2, timeline, avatar, outputs = show(False)
    notes += n2
    rate = st.get("source", {}).get("device_clock_rate")
    if rate and abs(rate - 1.0) > 0.03:
        notes.append(
            f"the audio output played {rate:.2f} s of audio per second (a virtual or "
            "overloaded device?); the show follows the device's clock, so picture and "
            "sound stay together"
        )
    res = ShowResult(st, timeline, outputs, notes)
    err = avatar.stats().get("avatar_error")
    if err or avatar.frames_shown == 0:
        res.window_failed = str(err or "the window showed no frame")
    else:
        outputs["window"] = f"{avatar.frames_shown} frames shown"
    return res


# ============================================================================ command


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "demo",
        help=HELP,
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--out",
        default=DEFAULT_OUT,
        metavar="DIR",
        help="where the corpus, model, track and outputs go (default: ./l2d-demo)",
    )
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
        default="best",
        choices=["best", "likely", "exchangeable"],
        help="online decoder path (paper Sec. III-B) (default: best)",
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
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    plan = make_plan(args)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise L2DError(f"--out {out}: cannot create the directory ({e})") from e
    steps = Steps(4, args.quiet)
    steps.say(f"learn2dance demo -> {out.resolve()}")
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
    if args.window:
        show = "window"
    elif args.headless:
        show, why = "headless", "--headless"
    else:
        ok, why = window_available()
        show = "window" if ok else "headless"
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
        res = run_window(out, model["path"], track_wav, plan, args, steps, size)
        if res.window_failed:
            steps.say(f"    the window failed: {res.window_failed}\n{GL_HINT}")
            if args.window:
                raise L2DError(f"--window: {res.window_failed} (see the hints above)")
            steps.say("    falling back to headless")
            show = "headless (window failed)"
            res = None
    if res is None:
        res = run_headless(out, model["path"], track_wav, plan, args, steps)
    steps.end("live", t0)

    # outputs: timeline, stats
    st = res.stats
    video_fps = plan.video_fps if "video" in res.outputs else None
    rows = timeline_rows(res.timeline, float(st["audio_seconds"]), track, video_fps)
    quality = timeline_quality(rows, track)
    run_desc = f"mode {args.mode}, seed {args.seed}, {show}, " + (
        f"replay look-ahead {args.lookahead} bars"
        if args.lookahead
        else "live decoding (no look-ahead)"
    )
    pj, pt = write_timeline(
        out, rows, {"track": str(track_wav), "model": str(model["path"]), "run": run_desc}
    )
    st["demo"] = {
        "show": show,
        "reason": why,
        "plan": {
            "pieces": plan.pieces,
            "train_options": list(plan.train_options),
            "seconds": plan.seconds,
            "video_size": list(plan.video_size),
            "video_fps": plan.video_fps,
            "pose_fps": plan.pose_fps,
        },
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
    from learn2dance.realtime.cli.live import _json_default

    stats_p.write_text(json.dumps(st, indent=1, default=_json_default) + "\n")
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
