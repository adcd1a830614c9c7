"""``l2d corpus bvh BVH AUDIO LABELS OUT_DIR``: add a BVH take, its music and its figure
labels to a corpus (a new one, or an existing one as a further piece).

LABELS formats
--------------
JSON (``.json``)::

    {"meter": 3,                                  # beats per bar (default: --meter)
     "bars": [t_0, t_1, ..., t_T],                # T+1 bar boundaries, seconds of AUDIO time
     "figures": [{"label": "W-22-1", "bars": 1}, {"label": "W-5-1", "bars": 2}, ...],
     "beats": [[time_s, position_in_bar], ...]}   # optional

``figures`` may be replaced by ``"labels": ["A", "B", ...]`` (one label per bar, each a
one-bar figure). This is the corpus ``piece.json`` layout, so a piece's own bars and
figures can be copied in.

Text (any other suffix): one line per figure, ``start_s label [n_bars]``, then a last
line with only the end time ``end_s``; a figure of ``n_bars`` bars is split into n equal
bars. ``#`` starts a comment. Example::

    0.52  W-0-2
    2.61  W-22-1
    4.70  W-5-1  2
    8.88

The labels are validated like a corpus piece.json (meter 1-16, increasing bar times,
label count = bar count, bars within the audio); a problem names LABELS and the field.

Motion time: BVH frame k is at audio time ``offset_s + k / fps`` (``--offset-s``,
default 0); some frame must fall inside the bars. ``--fps`` (> 0) resamples the motion
(e.g. CMU 120 fps -> 30; angles are interpolated on their unwrapped values); leave it out
to keep the BVH's frame rate. Units: BVH has none; ``--units`` labels the skeleton
(default: ``m`` if the rest skeleton is under 3 units tall, else ``cm``).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
from pathlib import Path

import numpy as np

from learn2dance.realtime.errors import CorpusError, ParameterError
from learn2dance.realtime.paths import check_output_path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bvh",
        help="add a BVH take + its audio + figure labels to a corpus",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("bvh", metavar="BVH", help="motion file (.bvh or .bvh.gz)")
    p.add_argument("audio", metavar="AUDIO", help="music file (wav, flac, ogg, mp3)")
    p.add_argument("labels", metavar="LABELS", help="bar times + figure labels (.json or text)")
    p.add_argument("out_dir", metavar="OUT_DIR", help="corpus directory (created or extended)")
    p.add_argument("--id", help="piece id (default: next free 'bNNN')")
    p.add_argument(
        "--meter",
        type=int,
        default=4,
        help="beats per bar (1-16) if LABELS has none (default 4)",
    )
    p.add_argument(
        "--offset-s", type=float, default=0.0, help="audio time of BVH frame 0, s (default 0)"
    )
    p.add_argument(
        "--fps",
        type=float,
        help="resample the motion to this frame rate, > 0 (default: keep the BVH's rate)",
    )
    p.add_argument("--skeleton", default="bvh", help="skeleton name in the corpus (default 'bvh')")
    p.add_argument("--units", choices=["cm", "m", "mm", "in"], help="length unit of the BVH")
    p.add_argument("--name", help="corpus name for a new corpus (default: OUT_DIR's name)")
    p.add_argument(
        "--reorder",
        choices=["none", "root", "all"],
        default="all",
        help="re-express joint rotations in the Euler order whose middle angle stays "
        "furthest from +-90 deg (gimbal lock) over the take; the rotations and FK are "
        "unchanged. Averaging and differencing Euler angles near gimbal lock fails (the CMU "
        "salsa root sits at ~87 deg in ZYX). Default: all joints",
    )
    p.set_defaults(func=run)


def check_meter_option(meter: int) -> int:
    """``--meter`` must be a whole number of beats per bar, 1-16 (the corpus format's range)."""
    if isinstance(meter, bool) or not isinstance(meter, int) or not 1 <= meter <= 16:
        raise ParameterError(
            f"--meter must be an integer number of beats per bar (1-16), got {meter!r}"
        )
    return meter


def read_labels(
    path: str | Path, meter: int
) -> tuple[int, np.ndarray, list[tuple[str, int]], np.ndarray | None]:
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
        return check_piece_fields(d, p)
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
    d = {"meter": meter, "bars": bars, "figures": [{"label": f, "bars": n} for f, n in figs]}
    return check_piece_fields(d, p)


ORDERS = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")


def reorder_joints(skeleton, angles: np.ndarray, joints: list[int]):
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


def run(args: argparse.Namespace) -> int:
    import soundfile as sf

    from learn2dance.offline.corpus.format import (
        Motion,
        check_bars_in_audio,
        motion_overlap_problem,
        write_corpus_json,
        write_piece,
    )
    from learn2dance.realtime.motion.bvh import read_bvh
    from learn2dance.realtime.motion.kinematics import Skeleton, forward_kinematics

    out = check_output_path(args.out_dir, kind="dir", option="OUT_DIR")
    check_meter_option(args.meter)
    if args.fps is not None and not (np.isfinite(args.fps) and args.fps > 0):
        raise ParameterError(
            f"--fps must be a frame rate > 0, got {args.fps:g} (leave --fps out to keep the "
            "BVH's frame rate)"
        )
    if not np.isfinite(args.offset_s):
        raise ParameterError(f"--offset-s must be a finite time in seconds, got {args.offset_s}")
    meter, bars, figs, beats = read_labels(args.labels, args.meter)
    src = Path(args.audio)
    if not src.is_file():
        raise CorpusError(src, None, "audio file not found")
    try:
        info = sf.info(str(src))
        sr, dur = int(info.samplerate), info.frames / info.samplerate
    except Exception:  # a format libsndfile cannot probe: decode it (audio_io's fallback)
        from learn2dance.realtime.audio.files import load_audio

        y, sr = load_audio(src)
        dur = len(y) / sr
    check_bars_in_audio(bars, dur, args.labels, f"the audio {src}")
    m = read_bvh(args.bvh)
    sk = m.skeleton
    rest, _ = forward_kinematics(sk, np.zeros((1, 3)), np.zeros((1, sk.n_joints, 3)))
    tall = float(np.ptp(rest[0, :, 1]))
    units = args.units or ("m" if tall < 3.0 else "cm")
    sk = Skeleton(sk.names, sk.parents, sk.offsets, sk.orders, units, sk.end_sites)
    if args.reorder != "none":
        joints = [0] if args.reorder == "root" else list(range(sk.n_joints))
        sk, angles = reorder_joints(sk, m.angles, joints)
    else:
        angles = m.angles
    ang = np.unwrap(angles.reshape(m.n_frames, -1), period=360.0, axis=0)
    root = m.root_pos
    fps = m.fps
    if args.fps is not None:
        t = np.arange(m.n_frames) / m.fps
        tn = np.arange(int(np.floor(t[-1] * args.fps)) + 1) / args.fps
        ang = np.stack([np.interp(tn, t, ang[:, d]) for d in range(ang.shape[1])], 1)
        root = np.stack([np.interp(tn, t, root[:, d]) for d in range(3)], 1)
        fps = float(args.fps)
    ang = (ang + 180.0) % 360.0 - 180.0
    motion = Motion(sk, fps, float(args.offset_s), root, ang.reshape(ang.shape[0], -1, 3))
    problem = motion_overlap_problem(bars, motion.start_s, fps, motion.n_frames)
    if problem:
        raise ParameterError(f"--offset-s {args.offset_s:g}: {args.bvh}: {problem}")
    # corpus: new or existing
    cj = out / "corpus.json"
    if cj.is_file():
        meta = json.loads(cj.read_text(encoding="utf-8"))
        ids = list(meta.get("pieces", []))
        skels = {n: Skeleton.load(out / rel) for n, rel in (meta.get("skeletons") or {}).items()}
        name = meta.get("name", out.name)
        gt = meta.get("ground_truth")
        if args.skeleton in skels and skels[args.skeleton].names != sk.names:
            raise CorpusError(
                cj,
                "skeletons",
                f"skeleton {args.skeleton!r} exists with other joints; use --skeleton NAME",
            )
    else:
        ids, skels, name, gt = [], {}, args.name or out.name, None
    skels.setdefault(args.skeleton, sk)
    pid = args.id or next(f"b{i:03d}" for i in range(10000) if f"b{i:03d}" not in ids)
    if pid in ids:
        raise ParameterError(f"piece id {pid!r} already in {cj}")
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
        skeleton_name=args.skeleton,
        source={"bvh": str(args.bvh), "audio": str(args.audio), "labels": str(args.labels)},
    )
    # validate the new piece (bars vs audio, label count, shapes, NaN) before the corpus
    # lists it, so a bad LABELS file never breaks an existing corpus
    from learn2dance.offline.corpus.format import _load_piece

    sk_dir = out / "skeletons"
    sk_dir.mkdir(parents=True, exist_ok=True)
    try:
        _load_piece(out, pid, skels, deep=True)
    except CorpusError as e:
        shutil.rmtree(pdir, ignore_errors=True)
        # name the input the problem came from, not the piece file that is now removed
        fld = e.field or ""
        if fld.startswith("audio"):
            origin = args.audio
        elif fld.startswith(("bars", "beats", "figures", "meter")):
            origin = args.labels
        else:
            origin = args.bvh
        raise CorpusError(
            origin, e.field, f"{e.message} (in the imported piece {pid}; nothing was added)"
        ) from e
    write_corpus_json(out, name, ids + [pid], skels, gt)
    print(
        f"added piece {pid} to {out}: {len(bars) - 1} bars, {len(figs)} figures, "
        f"{motion.n_frames} frames at {fps:g} fps, skeleton {args.skeleton!r} ({units})"
    )
    return 0
