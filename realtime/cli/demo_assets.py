"""The cached inputs of ``l2d demo``, each rebuilt only when what it depends on changes:

1. **corpus**: ``l2d corpus demo OUT/corpus`` (the built-in procedural corpus; reused
   while its files are unchanged: a SHA-256 over every file is kept in
   ``OUT/corpus/.l2d-demo.json``, :data:`STAMP`);
2. **model**: ``l2d train OUT/corpus -o OUT/model`` (reused while the corpus digest and
   the training options match ``OUT/model/.l2d-demo.json``);
3. **track**: a *new* procedural piece, not in the training corpus (``l2d corpus demo``
   with another seed, the piece in the model's meter, cut at a bar line after
   ``seconds``), written as ``OUT/demo_track.wav`` with its ground truth (bar times,
   patterns, the reference choreography) in ``OUT/demo_track.json``.

The offline steps run as ``l2d`` subprocesses (:func:`l2d_subprocess`): the live side
never imports the training stack, ``learn2dance.offline``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from learn2dance.realtime.cli.args import SEED_MAX
from learn2dance.realtime.cli.demo_progress import Steps, fmt_bpm, fmt_s
from learn2dance.realtime.errors import L2DError

#: bump when a cached step's output format changes (invalidates every cache)
DEMO_CACHE_VERSION = 1
STAMP = ".l2d-demo.json"
#: the demo track comes from ``l2d corpus demo --seed TRACK_SEED_OFFSET + seed``
TRACK_SEED_OFFSET = 1000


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
        meta = _cached_track(meta_p, want)
        if meta is not None:
            steps.end("track", t0, "unchanged: reused")
            return meta
    src = out / "track-src"
    corpus_json, piece = _track_piece(src, tseed, meter, plan, steps)
    y, sr = load_audio(src / "pieces" / piece["id"] / piece["audio"]["file"])
    bars = np.asarray(piece["bars"], float)
    y, k = cut_at_bar(y, sr, bars, plan.seconds)
    n = len(y)
    sf.write(str(wav), np.round(y * 32767).astype(np.int16), sr, subtype="PCM_16", format="WAV")
    units = unit_labels(piece["figures"])
    patterns = list(piece.get("source", {}).get("bar_patterns", []))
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


def _cached_track(meta_p: Path, want: dict[str, Any]) -> dict[str, Any] | None:
    """The cached track's JSON when it was made with the settings ``want``, else None."""
    try:
        meta = json.loads(meta_p.read_text())
        ok = all(meta.get("params", {}).get(k) == v for k, v in want.items())
    except ValueError:
        ok = False
    return meta if ok else None


def _track_piece(
    src: Path, tseed: int, meter: int, plan: DemoPlan, steps: Steps
) -> tuple[dict, dict]:
    """``l2d corpus demo src --seed tseed``: (its corpus.json, the piece in ``meter``, or
    the first piece when none is)."""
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
    return corpus_json, piece


def cut_at_bar(
    y: np.ndarray, sr: int, bars: np.ndarray, seconds: float, tail_s: float = 1.0
) -> tuple[np.ndarray, int]:
    """Cut audio ``y`` (rate ``sr``) at a bar line: the smallest number ``k`` of whole
    bars (at least 4, at most all) reaching ``seconds``, plus ``tail_s`` of audio with a
    0.8 s fade-out from the bar line, silence after. ``bars``: bar times (s), one more
    than the bars. Returns (the cut copy, k)."""
    n_bars = len(bars) - 1
    k = int(np.searchsorted(bars, seconds - 1e-9))
    k = int(np.clip(k, min(4, n_bars), n_bars))
    end_s = float(bars[k])
    n = min(len(y), int(round((end_s + tail_s) * sr)))
    y = y[:n].copy()
    fade = np.linspace(1.0, 0.0, int(round(0.8 * sr)), dtype=np.float32)
    a = max(0, int(round(end_s * sr)))
    seg = y[a : a + fade.size]
    seg *= fade[: seg.size]
    y[a + fade.size :] = 0.0
    return y, k
