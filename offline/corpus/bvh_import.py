"""Add a BVH take, its music and its figure labels to a corpus (a new one, or an existing
one as a further piece): the library side of ``l2d corpus bvh``
(:mod:`learn2dance.offline.cli.corpus_bvh` documents the LABELS formats and the options).

Steps of :func:`import_bvh`: check the options; read and validate the labels
(:func:`read_labels`, like a corpus piece.json); probe the audio and check the bars lie
inside it; read the BVH, label its units, re-express its joint rotations in the Euler
order furthest from gimbal lock (:func:`reorder_joints`), resample it to ``fps`` and check
that it overlaps the bars; open or start the corpus; write the piece; validate it as
``l2d corpus check`` would (removing it and naming the input the problem came from if it
fails), and only then list it in ``corpus.json``.

Units: times in seconds, frame rates in frames per second, angles in degrees.
"""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from learn2dance.realtime.errors import CorpusError, ParameterError

if TYPE_CHECKING:
    from learn2dance.offline.corpus.format import Motion
    from learn2dance.realtime.motion.kinematics import Skeleton

#: the Tait-Bryan orders :func:`reorder_joints` chooses from
ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")

#: what :func:`read_labels` returns: (meter, bar boundaries (T+1,) s, figures
#: [(label, n_bars)], beats (B, 2) or None)
Labels = tuple[int, np.ndarray, list[tuple[str, int]], np.ndarray | None]


def check_meter_option(meter: int) -> int:
    """``--meter`` must be a whole number of beats per bar, 1-16 (the corpus format's range)."""
    if isinstance(meter, bool) or not isinstance(meter, int) or not 1 <= meter <= 16:
        raise ParameterError(
            f"--meter must be an integer number of beats per bar (1-16), got {meter!r}"
        )
    return meter


def read_labels(path: str | Path, meter: int) -> Labels:
    """(meter, bar boundaries (T+1,), figures [(label, n_bars)], beats (B, 2) or None).

    ``meter`` (the ``--meter`` option, 1-16) is used when the file gives none. The result
    is validated like a piece.json (:func:`~learn2dance.offline.corpus.format.check_piece_fields`):
    a problem raises :class:`CorpusError` naming this file and the field."""
    from learn2dance.offline.corpus.format import check_piece_fields

    check_meter_option(meter)
    p = Path(path)
    if not p.is_file():
        raise CorpusError(p, None, "labels file not found")
    text = p.read_text(encoding="utf-8")
    if p.suffix.lower() == ".json":
        d = _json_labels(p, text, meter)
    else:
        d = _text_labels(p, text, meter)
    return check_piece_fields(d, p)


def _json_labels(p: Path, text: str, meter: int) -> dict[str, Any]:
    """A JSON labels file as piece.json fields (``labels`` [per bar] become one-bar
    figures; ``meter`` defaults to ``meter``)."""
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise CorpusError(p, None, f"not valid JSON ({e})") from e
    if not isinstance(d, dict):
        raise CorpusError(p, None, "must be a JSON object with 'bars' and 'figures'")
    if "figures" not in d and "labels" in d:
        labs = d["labels"]
        if not isinstance(labs, list):
            raise CorpusError(p, "labels", "must be a list of labels, one per bar")
        d = dict(d, figures=[{"label": str(x), "bars": 1} for x in labs])
    elif "figures" not in d:
        raise CorpusError(p, "figures", "give 'figures' [{label, bars}] or 'labels' [per bar]")
    d.setdefault("meter", meter)
    return d


def _text_labels(p: Path, text: str, meter: int) -> dict[str, Any]:
    """A text labels file (``start_s label [n_bars]`` lines, then ``end_s``) as piece.json
    fields: a figure of n bars is split into n equal bars."""
    starts, end = _figure_lines(p, text)
    bars: list[float] = []
    figs = []
    edges = [s[0] for s in starts] + [end]
    for i, (t, lab, n) in enumerate(starts):
        t1 = edges[i + 1]
        if t1 <= t:
            raise CorpusError(p, f"figure {i + 1}", "start times must increase")
        bars.extend(t + (t1 - t) * k / n for k in range(n))
        figs.append((lab, n))
    bars.append(end)
    return {"meter": meter, "bars": bars, "figures": [{"label": f, "bars": n} for f, n in figs]}


def _figure_lines(p: Path, text: str) -> tuple[list[tuple[float, str, int]], float]:
    """The ``(start_s, label, n_bars)`` figure lines of a text labels file and its end
    time (the first line with only a time; ``#`` starts a comment)."""
    starts: list[tuple[float, str, int]] = []
    end = None
    for ln, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = re.split(r"[\s,;]+", line)
        try:
            t = float(parts[0])
            n = int(parts[2]) if len(parts) > 2 else 1
        except ValueError:
            raise CorpusError(
                p, f"line {ln}", f"expected 'start_s label [n_bars]', got {line!r}"
            ) from None
        if not np.isfinite(t):
            raise CorpusError(p, f"line {ln}", f"time must be a finite number, got {parts[0]!r}")
        if len(parts) == 1:
            end = t
            break
        if n < 1:
            raise CorpusError(p, f"line {ln}", "n_bars must be >= 1")
        starts.append((t, parts[1], n))
    if not starts or end is None:
        raise CorpusError(p, None, "need figure lines and a final line with the end time")
    return starts, end


def reorder_joints(
    skeleton: Skeleton, angles: np.ndarray, joints: list[int]
) -> tuple[Skeleton, np.ndarray]:
    """Re-express each joint in ``joints`` in the Tait-Bryan order that keeps its middle
    angle furthest from +-90 deg over the take (smallest max |middle|). Rotations, hence FK,
    are unchanged. Returns ``(skeleton, angles (F, J, 3))``."""
    from learn2dance.realtime.motion.kinematics import Skeleton, euler_to_matrix, matrix_to_euler

    ang = np.array(angles, float)
    orders = list(skeleton.orders)
    for j in joints:
        r = euler_to_matrix(ang[:, j], orders[j])
        best, best_e, best_m = orders[j], ang[:, j], np.inf
        for o in ORDERS:
            e = matrix_to_euler(r, o)
            m = float(np.abs(e[:, 1]).max())
            if m < best_m - 1e-6 or (o == orders[j] and m <= best_m + 1e-6):
                best, best_e, best_m = o, e, m
        if best != orders[j]:
            orders[j] = best
            ang[:, j] = np.unwrap(best_e, period=360.0, axis=0)
    sk = Skeleton(
        skeleton.names,
        skeleton.parents,
        skeleton.offsets,
        orders,
        skeleton.units,
        skeleton.end_sites,
    )
    return sk, ang


@dataclass
class BvhTake:
    """The inputs of one :func:`import_bvh` and how to read them (the ``l2d corpus bvh``
    arguments): ``fps`` None keeps the BVH's frame rate, ``units`` None guesses it
    (``m`` under 3 units tall, else ``cm``), ``reorder`` is ``"none"``, ``"root"`` or
    ``"all"`` (:func:`reorder_joints`)."""

    bvh: str | Path
    audio: str | Path
    labels: str | Path
    meter: int = 4
    offset_s: float = 0.0
    fps: float | None = None
    units: str | None = None
    reorder: str = "all"


@dataclass
class ImportedTake:
    """What :func:`import_bvh` added: the piece id, its numbers of bars, figures and
    motion frames, the motion frame rate, the skeleton name and its length unit."""

    piece_id: str
    n_bars: int
    n_figures: int
    n_frames: int
    fps: float
    skeleton: str
    units: str


@dataclass
class _CorpusListing:
    """An existing ``corpus.json`` (or a new corpus's defaults): piece ids, skeletons by
    name, corpus name and ground truth."""

    ids: list[str]
    skeletons: dict[str, Skeleton]
    name: str
    ground_truth: Any


def check_take_options(take: BvhTake) -> None:
    """Raise :class:`ParameterError` for a ``--meter`` outside 1-16, a ``--fps`` that is
    not a frame rate > 0, or a non-finite ``--offset-s``."""
    check_meter_option(take.meter)
    if take.fps is not None and not (np.isfinite(take.fps) and 0 < take.fps <= 1000):
        raise ParameterError(
            f"--fps must be a frame rate in (0, 1000], got {take.fps:g} (leave --fps out to keep the "
            "BVH's frame rate)"
        )
    if not np.isfinite(take.offset_s):
        raise ParameterError(f"--offset-s must be a finite time in seconds, got {take.offset_s}")


def import_bvh(
    take: BvhTake,
    out: str | Path,
    *,
    piece_id: str | None = None,
    skeleton: str = "bvh",
    name: str | None = None,
) -> ImportedTake:
    """Add ``take`` to the corpus directory ``out`` (created, or extended) as piece
    ``piece_id`` (default: the next free ``bNNN``) with skeleton ``skeleton``; ``name``
    names a new corpus (default: ``out``'s name). Nothing is listed in ``corpus.json``
    unless the piece validates; a problem raises :class:`CorpusError` (naming the input it
    came from) or :class:`ParameterError`."""
    from learn2dance.offline.corpus.format import (
        check_bars_in_audio,
        piece_id_ok,
        write_corpus_json,
    )

    out = Path(out)
    check_take_options(take)
    meter, bars, figs, beats = read_labels(take.labels, take.meter)
    src = Path(take.audio)
    if not src.is_file():
        raise CorpusError(src, None, "audio file not found")
    sr, dur = _audio_rate_and_duration(src)
    check_bars_in_audio(bars, dur, take.labels, f"the audio {src}")
    motion = read_take_motion(take, bars)
    listing = _corpus_listing(out, skeleton, motion.skeleton, name)
    listing.skeletons.setdefault(skeleton, motion.skeleton)
    ids = listing.ids
    pid = piece_id or next(f"b{i:03d}" for i in range(10000) if f"b{i:03d}" not in ids)
    if not piece_id_ok(pid):
        raise ParameterError(f"--id {pid!r} must be one folder name (no '/', '\\', '..')")
    if pid in ids:
        raise ParameterError(f"piece id {pid!r} already in {out / 'corpus.json'}")
    _write_take_piece(out, pid, take, (meter, bars, figs, beats), sr, dur, motion, skeleton)
    _validate_new_piece(out, pid, listing.skeletons, take)
    write_corpus_json(out, listing.name, ids + [pid], listing.skeletons, listing.ground_truth)
    return ImportedTake(
        pid, len(bars) - 1, len(figs), motion.n_frames, motion.fps, skeleton, motion.skeleton.units
    )


def _audio_rate_and_duration(src: Path) -> tuple[int, float]:
    """(sample rate Hz, duration s) of an audio file, from its header or, for a format
    libsndfile cannot probe, by decoding it."""
    import soundfile as sf

    try:
        info = sf.info(str(src))
        sr, dur = int(info.samplerate), info.frames / info.samplerate
    except Exception:  # a format libsndfile cannot probe: decode it (audio_io's fallback)
        from learn2dance.realtime.audio.files import load_audio

        y, sr = load_audio(src)
        dur = len(y) / sr
    return sr, dur


def read_take_motion(take: BvhTake, bars: np.ndarray) -> Motion:
    """The BVH as corpus motion: units labelled, joints reordered (``take.reorder``),
    resampled to ``take.fps``, angles wrapped to [-180, 180), frame k at
    ``take.offset_s + k / fps``; raises :class:`ParameterError` if no frame falls inside
    the bars ``[bars[0], bars[-1])``."""
    from learn2dance.offline.corpus.format import Motion, motion_overlap_problem
    from learn2dance.realtime.motion.bvh import read_bvh
    from learn2dance.realtime.motion.kinematics import Skeleton, forward_kinematics

    m = read_bvh(take.bvh)
    if m.n_frames == 0:
        raise CorpusError(take.bvh, "Frames", "the BVH has no frames: a take needs motion")
    sk = m.skeleton
    rest, _ = forward_kinematics(sk, np.zeros((1, 3)), np.zeros((1, sk.n_joints, 3)))
    tall = float(np.ptp(rest[0, :, 1]))
    units = take.units or ("m" if tall < 3.0 else "cm")
    sk = Skeleton(sk.names, sk.parents, sk.offsets, sk.orders, units, sk.end_sites)
    if take.reorder != "none":
        joints = [0] if take.reorder == "root" else list(range(sk.n_joints))
        sk, angles = reorder_joints(sk, m.angles, joints)
    else:
        angles = m.angles
    ang = np.unwrap(angles.reshape(m.n_frames, -1), period=360.0, axis=0)
    root = m.root_pos
    fps = m.fps
    if take.fps is not None:
        t = np.arange(m.n_frames) / m.fps
        tn = np.arange(int(np.floor(t[-1] * take.fps)) + 1) / take.fps
        ang = np.stack([np.interp(tn, t, ang[:, d]) for d in range(ang.shape[1])], 1)
        root = np.stack([np.interp(tn, t, root[:, d]) for d in range(3)], 1)
        fps = float(take.fps)
    ang = (ang + 180.0) % 360.0 - 180.0
    motion = Motion(sk, fps, float(take.offset_s), root, ang.reshape(ang.shape[0], -1, 3))
    problem = motion_overlap_problem(bars, motion.start_s, fps, motion.n_frames)
    if problem:
        raise ParameterError(f"--offset-s {take.offset_s:g}: {take.bvh}: {problem}")
    return motion


def _corpus_listing(out: Path, skeleton: str, sk: Skeleton, name: str | None) -> _CorpusListing:
    """The listing of the corpus in ``out`` (a new one's if it has no ``corpus.json``);
    raises if it has a skeleton ``skeleton`` with other joints than ``sk``."""
    from learn2dance.realtime.motion.kinematics import Skeleton

    cj = out / "corpus.json"
    if not cj.is_file():
        return _CorpusListing([], {}, name or out.name, None)
    meta = json.loads(cj.read_text(encoding="utf-8"))
    ids = list(meta.get("pieces", []))
    skels = {n: Skeleton.load(out / rel) for n, rel in (meta.get("skeletons") or {}).items()}
    if skeleton in skels and skels[skeleton].names != sk.names:
        raise CorpusError(
            cj,
            "skeletons",
            f"skeleton {skeleton!r} exists with other joints; use --skeleton NAME",
        )
    return _CorpusListing(ids, skels, meta.get("name", out.name), meta.get("ground_truth"))


def _write_take_piece(
    out: Path,
    pid: str,
    take: BvhTake,
    labels: Labels,
    sr: int,
    dur: float,
    motion: Motion,
    skeleton: str,
) -> None:
    """Copy the audio into ``pieces/pid`` and write the piece (labels, motion)."""
    from learn2dance.offline.corpus.format import write_piece

    meter, bars, figs, beats = labels
    src = Path(take.audio)
    pdir = out / "pieces" / pid
    pdir.mkdir(parents=True, exist_ok=True)
    suffix = "".join(src.suffixes[-1:]) or ".wav"
    shutil.copyfile(src, pdir / f"audio{suffix}")
    write_piece(
        out,
        pid,
        meter=meter,
        bar_times=bars,
        figures=figs,
        audio_file=f"audio{suffix}",
        sample_rate=sr,
        duration_s=dur,
        beats=beats,
        motion=motion,
        skeleton_name=skeleton,
        source={"bvh": str(take.bvh), "audio": str(take.audio), "labels": str(take.labels)},
    )


def _validate_new_piece(out: Path, pid: str, skels: dict[str, Skeleton], take: BvhTake) -> None:
    """Validate the new piece (bars vs audio, label count, shapes, NaN) before the corpus
    lists it, so a bad LABELS file never breaks an existing corpus: on a problem remove
    the piece and raise it against the input it came from (audio, labels or BVH)."""
    from learn2dance.offline.corpus.format import _load_piece

    pdir = out / "pieces" / pid
    sk_dir = out / "skeletons"
    sk_dir.mkdir(parents=True, exist_ok=True)
    try:
        _load_piece(out, pid, skels, deep=True)
    except CorpusError as e:
        shutil.rmtree(pdir, ignore_errors=True)
        # name the input the problem came from, not the piece file that is now removed
        fld = e.field or ""
        if fld.startswith("audio"):
            origin = take.audio
        elif fld.startswith(("bars", "beats", "figures", "meter")):
            origin = take.labels
        else:
            origin = take.bvh
        raise CorpusError(
            origin, e.field, f"{e.message} (in the imported piece {pid}; nothing was added)"
        ) from e
