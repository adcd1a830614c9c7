"""The learn2dance corpus format: a human-editable directory of JSON + audio + ``.npz``.

See ``docs/corpus-format.md`` for the full description. In short::

    CORPUS/
      corpus.json                 {"format": "learn2dance.corpus", "version": 1, "name": ...,
                                   "pieces": ["p000", ...], "skeletons": {"name": "skeletons/x.json"},
                                   "ground_truth": {...} (optional, procedural corpora)}
      skeletons/<name>.json       a :class:`~learn2dance.realtime.motion.kinematics.Skeleton`
      pieces/<id>/piece.json      meter, audio, bar boundaries, figures, motion (below)
      pieces/<id>/audio.wav       any format soundfile/librosa reads (wav, flac, ogg, mp3)
      pieces/<id>/motion.npz      root_pos (F, 3), angles (F, J, 3) degrees, joint_names (J,),
                                  optional positions (F, J, 3)

``piece.json``::

    {"id": "p000", "meter": 3,
     "audio": {"file": "audio.wav", "sample_rate": 22050, "duration_s": 61.2} | null,
     "bars": [t_0, t_1, ..., t_T],          # T+1 boundaries (s); bar i is [t_i, t_{i+1})
     "beats": [[time_s, position_in_bar], ...]   (optional; position 1 = downbeat)
     "figures": [{"label": "F03", "bars": 1}, {"label": "F07", "bars": 2}, ...],
     "motion": {"file": "motion.npz", "skeleton": "demo", "fps": 30.0, "start_s": 0.0} | null,
     "flags": ["no_motion", ...]            (optional, informational)
     "source": {...}                        (optional, provenance)}

The figures' ``bars`` add up to T: a figure spanning several bars is one entry with
``"bars": n``. Motion frame k is at audio time ``start_s + k / fps``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from learn2dance.realtime.errors import CorpusError
from learn2dance.realtime.modeldir import MAX_JSON_DEPTH, json_depth
from learn2dance.realtime.motion.kinematics import Skeleton

FORMAT = "learn2dance.corpus"
VERSION = 1
#: tolerance (s) for a bar ending after the audio ends
BAR_END_TOLERANCE_S = 0.05


def unit_label(label: str, part: int, n_bars: int) -> str:
    """Bar-unit label of bar ``part`` (0-based) of an ``n_bars``-bar figure ``label``."""
    return label if n_bars == 1 else f"{label}#{part + 1}/{n_bars}"


def split_unit_label(unit: str) -> tuple[str, int, int]:
    """Inverse of :func:`unit_label`: ``"F07#2/3"`` -> ``("F07", 1, 3)``."""
    if "#" in unit:
        lab, frac = unit.rsplit("#", 1)
        k, n = frac.split("/")
        return lab, int(k) - 1, int(n)
    return unit, 0, 1


@dataclass
class Motion:
    """Motion of one piece: frame k is at audio time ``start_s + k / fps``."""

    skeleton: Skeleton
    fps: float
    start_s: float
    root_pos: np.ndarray  # (F, 3)
    angles: np.ndarray  # (F, J, 3) degrees
    positions: np.ndarray | None = None  # (F, J, 3) optional

    @property
    def n_frames(self) -> int:
        return int(self.angles.shape[0])

    def frame_times(self) -> np.ndarray:
        return self.start_s + np.arange(self.n_frames) / self.fps


@dataclass
class Piece:
    """One piece of a corpus (music + bars + figure labels + motion)."""

    id: str
    dir: Path
    meter: int
    bar_times: np.ndarray  # (T+1,)
    figures: list[tuple[str, int]]  # (label, n_bars)
    audio_file: Path | None = None
    sample_rate: int | None = None
    duration_s: float | None = None
    beats: np.ndarray | None = None  # (B, 2) time, position
    motion_info: dict[str, Any] | None = None
    skeleton: Skeleton | None = None
    flags: list[str] = field(default_factory=list)
    source: dict[str, Any] = field(default_factory=dict)

    @property
    def n_bars(self) -> int:
        return len(self.bar_times) - 1

    @property
    def has_audio(self) -> bool:
        return self.audio_file is not None

    @property
    def has_motion(self) -> bool:
        return self.motion_info is not None

    def bar_labels(self) -> list[str]:
        """The figure label of every bar (a multi-bar figure's label repeats)."""
        out: list[str] = []
        for lab, n in self.figures:
            out.extend([lab] * n)
        return out

    def bar_units(self) -> list[tuple[str, int, int]]:
        """Per bar: (figure label, part index 0..n-1, n_bars of the figure)."""
        out: list[tuple[str, int, int]] = []
        for lab, n in self.figures:
            out.extend((lab, k, n) for k in range(n))
        return out

    def bar_unit_labels(self) -> list[str]:
        """Per bar, the *bar unit* label the models use: the figure label for a one-bar
        figure, ``"LABEL#k/n"`` for bar k (1-based) of an n-bar figure."""
        return [unit_label(lab, k, n) for lab, k, n in self.bar_units()]

    def figure_spans(self) -> list[tuple[str, int, int]]:
        """Per figure instance: (label, first bar index, n_bars)."""
        out, b = [], 0
        for lab, n in self.figures:
            out.append((lab, b, n))
            b += n
        return out

    def load_audio(self, sr: int | None = None, mono: bool = True) -> tuple[np.ndarray, int]:
        """Audio samples (float32) and sample rate; resampled to ``sr`` if given."""
        if self.audio_file is None:
            raise CorpusError(self.dir / "piece.json", "audio", "this piece has no audio")
        from learn2dance.realtime.audio.files import load_audio

        return load_audio(self.audio_file, sr=sr, mono=mono)

    def load_motion(self) -> Motion:
        if self.motion_info is None or self.skeleton is None:
            raise CorpusError(self.dir / "piece.json", "motion", "this piece has no motion")
        f = confined(self.dir, self.motion_info["file"], self.dir / "piece.json", "motion.file")
        arr = _load_npz(f)
        return Motion(
            skeleton=self.skeleton,
            fps=float(self.motion_info["fps"]),
            start_s=float(self.motion_info.get("start_s", 0.0)),
            root_pos=arr["root_pos"].astype(float),
            angles=arr["angles"].astype(float),
            positions=arr["positions"].astype(float) if "positions" in arr else None,
        )


@dataclass
class Corpus:
    dir: Path
    name: str
    pieces: list[Piece]
    skeletons: dict[str, Skeleton]
    ground_truth: dict[str, Any] = field(default_factory=dict)

    def labels(self) -> list[str]:
        """Sorted distinct figure labels over all pieces."""
        return sorted({lab for p in self.pieces for lab, _ in p.figures})

    def subset(self, ids: list[str]) -> Corpus:
        keep = set(ids)
        return Corpus(
            self.dir,
            self.name,
            [p for p in self.pieces if p.id in keep],
            self.skeletons,
            self.ground_truth,
        )


# ----------------------------------------------------------------------------- reading


def _read_json(path: Path) -> Any:
    if not path.is_file():
        raise CorpusError(path, None, "file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise CorpusError(path, None, f"cannot read ({type(e).__name__}: {e})") from e
    if json_depth(text) > MAX_JSON_DEPTH:
        raise CorpusError(path, None, f"nested deeper than {MAX_JSON_DEPTH} levels")
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError) as e:
        raise CorpusError(path, None, f"not valid JSON ({e})") from e


def _load_npz(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise CorpusError(path, None, "motion file not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception as e:
        raise CorpusError(path, None, f"unreadable .npz ({type(e).__name__}: {e})") from e


def confined(base: Path, rel: Any, where: Path, fld: str) -> Path:
    """``base / rel`` for a path field of a corpus file: a relative path that stays inside
    ``base`` (no absolute path, no ``..``, no symbolic link out of it), so a corpus is
    portable and a downloaded one cannot make the tools read files elsewhere."""
    if not isinstance(rel, str) or not rel or "\x00" in rel:
        raise CorpusError(where, fld, f"must be a relative file name, got {rel!r}")
    r = Path(rel)
    if r.is_absolute() or r.drive or ".." in r.parts or "\\" in rel:
        raise CorpusError(where, fld, f"{rel!r} must be a path inside {base}")
    f = base / r
    try:
        inside = f.resolve().is_relative_to(base.resolve())
    except (OSError, RuntimeError):  # RuntimeError: a symbolic link loop
        inside = False
    if not inside:
        raise CorpusError(where, fld, f"{rel!r} leads outside {base} (a symbolic link?)")
    return f


def piece_id_ok(pid: str) -> bool:
    """A piece id is one folder name under ``pieces/`` (no separators, not . or ..)."""
    return bool(pid) and pid not in (".", "..") and not any(c in pid for c in "/\\\x00:")


def _num(v: Any, path: Path, fld: str, *, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise CorpusError(path, fld, f"must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise CorpusError(path, fld, f"must be > 0, got {v!r}")
    return float(v)


def load_corpus(corpus_dir: str | Path, *, deep: bool = False) -> Corpus:
    """Load and validate a corpus directory.

    With ``deep=True`` every motion file is opened and checked too (shapes, joint names,
    NaN, at least one frame inside the bars) and audio headers are read; ``l2d corpus
    check`` (and ``l2d train`` / ``l2d eval``) use this. Raises
    :class:`CorpusError` naming the file and field on the first problem.
    """
    root = Path(corpus_dir)
    if not root.is_dir():
        raise CorpusError(root, None, "corpus directory not found")
    cj = root / "corpus.json"
    meta = _read_json(cj)
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CorpusError(cj, "format", f"must be {FORMAT!r}")
    if meta.get("version") != VERSION:
        raise CorpusError(cj, "version", f"must be {VERSION}, got {meta.get('version')!r}")
    ids = meta.get("pieces")
    if not isinstance(ids, list) or not ids or not all(isinstance(i, str) for i in ids):
        raise CorpusError(cj, "pieces", "must be a non-empty list of piece directory names")
    if len(set(ids)) != len(ids):
        raise CorpusError(cj, "pieces", "piece ids must be unique")
    bad = [i for i in ids if not piece_id_ok(i)]
    if bad:
        raise CorpusError(cj, "pieces", f"{bad[0]!r} is not a folder name under pieces/")
    skels: dict[str, Skeleton] = {}
    sk_meta = meta.get("skeletons", {}) or {}
    if not isinstance(sk_meta, dict):
        raise CorpusError(cj, "skeletons", "must map skeleton names to JSON files")
    for name, rel in sk_meta.items():
        if not isinstance(rel, str) or not rel:
            raise CorpusError(cj, f"skeletons.{name}", "must be a skeleton JSON path (relative)")
        skels[name] = Skeleton.load(confined(root, rel, cj, f"skeletons.{name}"))
    pieces = [_load_piece(root, pid, skels, deep=deep) for pid in ids]
    return Corpus(
        root, str(meta.get("name", root.name)), pieces, skels, meta.get("ground_truth", {}) or {}
    )


def check_piece_fields(
    d: dict[str, Any], path: str | Path
) -> tuple[int, np.ndarray, list[tuple[str, int]], np.ndarray | None]:
    """Validate the ``meter``, ``bars``, ``figures`` and ``beats`` of a ``piece.json``-like
    dict (``l2d corpus bvh`` labels files use the same layout). Returns ``(meter, bar
    times (T+1,), [(label, n_bars)], beats (B, 2) or None)``; raises :class:`CorpusError`
    naming ``path`` and the field on the first problem."""
    path = Path(path)
    meter = d.get("meter")
    if not isinstance(meter, int) or isinstance(meter, bool) or not 1 <= meter <= 16:
        raise CorpusError(
            path, "meter", f"must be an integer number of beats per bar (1-16), got {meter!r}"
        )
    # bars
    bars = d.get("bars")
    if not isinstance(bars, list) or len(bars) < 2:
        raise CorpusError(path, "bars", "must be a list of at least 2 bar boundary times (s)")
    bt = np.array([_num(v, path, f"bars[{i}]") for i, v in enumerate(bars)])
    nonincr = np.nonzero(np.diff(bt) <= 0)[0]
    if nonincr.size:
        i = int(nonincr[0])
        raise CorpusError(
            path, f"bars[{i + 1}]", f"times must increase: {bt[i + 1]} follows {bt[i]}"
        )
    if bt[0] < 0:
        raise CorpusError(path, "bars[0]", f"must be >= 0 s, got {bt[0]}")
    # figures
    figs = d.get("figures")
    if not isinstance(figs, list) or not figs:
        raise CorpusError(path, "figures", "must be a non-empty list of {label, bars}")
    figures: list[tuple[str, int]] = []
    for i, f in enumerate(figs):
        if not isinstance(f, dict) or not isinstance(f.get("label"), str) or not f["label"]:
            raise CorpusError(path, f"figures[{i}].label", "must be a non-empty string")
        nb = f.get("bars", 1)
        if not isinstance(nb, int) or isinstance(nb, bool) or nb < 1:
            raise CorpusError(path, f"figures[{i}].bars", f"must be an integer >= 1, got {nb!r}")
        figures.append((f["label"], nb))
    n_lab = sum(n for _, n in figures)
    if n_lab != len(bt) - 1:
        raise CorpusError(
            path,
            "figures",
            f"the figures cover {n_lab} bars but 'bars' defines {len(bt) - 1} bars "
            f"({len(bt)} boundaries): label count must equal bar count",
        )
    # beats
    beats = None
    if d.get("beats") is not None:
        bl = d["beats"]
        if not isinstance(bl, list):
            raise CorpusError(path, "beats", "must be a list of [time_s, position_in_bar]")
        rows = []
        for i, b in enumerate(bl):
            if not (isinstance(b, list) and len(b) == 2):
                raise CorpusError(path, f"beats[{i}]", "must be [time_s, position_in_bar]")
            rows.append((_num(b[0], path, f"beats[{i}][0]"), _num(b[1], path, f"beats[{i}][1]")))
        beats = np.array(rows, float).reshape(-1, 2)
        if beats.shape[0] > 1 and np.any(np.diff(beats[:, 0]) <= 0):
            i = int(np.nonzero(np.diff(beats[:, 0]) <= 0)[0][0]) + 1
            raise CorpusError(path, f"beats[{i}]", "beat times must increase")
    return meter, bt, figures, beats


def check_bars_in_audio(
    bt: np.ndarray, duration_s: float, path: str | Path, audio: str = "the audio"
) -> None:
    """Raise :class:`CorpusError` (``path``, ``bars[i]``) if a bar boundary lies more than
    :data:`BAR_END_TOLERANCE_S` after the end of the audio (``duration_s`` long)."""
    if bt[-1] > duration_s + BAR_END_TOLERANCE_S:
        over = int(np.nonzero(bt > duration_s + BAR_END_TOLERANCE_S)[0][0])
        raise CorpusError(
            path,
            f"bars[{over}]",
            f"bar boundary {bt[over]:.3f} s lies outside {audio} ({duration_s:.3f} s long)",
        )


def motion_overlap_problem(bt: np.ndarray, start_s: float, fps: float, n_frames: int) -> str | None:
    """None if some motion frame (frame k at ``start_s + k / fps``) falls inside the bars
    ``[bt[0], bt[-1])``, else a sentence saying where the motion and the bars are."""
    t = start_s + np.arange(n_frames) / fps
    if n_frames and np.any((t >= bt[0]) & (t < bt[-1])):
        return None
    span = f"{t[0]:.3f}-{t[-1]:.3f} s" if n_frames else "no frames"
    return (
        f"the motion ({n_frames} frames at {fps:g} fps from start_s = {start_s:g} s: "
        f"{span}) does not overlap the bars ({bt[0]:.3f}-{bt[-1]:.3f} s); "
        "motion frame k is at start_s + k / fps"
    )


def _load_piece(root: Path, pid: str, skels: dict[str, Skeleton], *, deep: bool) -> Piece:
    pdir = root / "pieces" / pid
    pj = pdir / "piece.json"
    d = _read_json(pj)
    if not isinstance(d, dict):
        raise CorpusError(pj, None, "must be a JSON object")
    meter, bt, figures, beats = check_piece_fields(d, pj)
    audio_file, sr, dur = _piece_audio(d.get("audio"), pj, pdir, bt, deep=deep)
    minfo = d.get("motion")
    skel = _piece_motion_skeleton(minfo, pj, pdir, pid, bt, skels, deep=deep)
    flags = d.get("flags", []) or []
    return Piece(
        id=str(d.get("id", pid)),
        dir=pdir,
        meter=meter,
        bar_times=bt,
        figures=figures,
        audio_file=audio_file,
        sample_rate=sr,
        duration_s=dur,
        beats=beats,
        motion_info=minfo,
        skeleton=skel,
        flags=[str(f) for f in flags],
        source=d.get("source", {}) or {},
    )


def _piece_audio(
    a: Any, pj: Path, pdir: Path, bt: np.ndarray, *, deep: bool
) -> tuple[Path | None, int | None, float | None]:
    """``(audio file, sample rate, duration_s)`` of a piece.json ``audio`` entry (all None
    for ``"audio": null``), checked against the bars (and, if ``deep``, the file header)."""
    if a is None:
        return None, None, None
    if not isinstance(a, dict) or not isinstance(a.get("file"), str):
        raise CorpusError(pj, "audio.file", "must name the audio file (or set 'audio': null)")
    audio_file = confined(pdir, a["file"], pj, "audio.file")
    if not audio_file.is_file():
        raise CorpusError(audio_file, None, f"audio file named in {pj} (audio.file) not found")
    if "sample_rate" not in a:
        raise CorpusError(pj, "audio.sample_rate", "missing sample rate (Hz)")
    sr = int(_num(a["sample_rate"], pj, "audio.sample_rate", positive=True))
    if "duration_s" not in a:
        raise CorpusError(pj, "audio.duration_s", "missing audio duration (s)")
    dur = _num(a["duration_s"], pj, "audio.duration_s", positive=True)
    check_bars_in_audio(bt, dur, pj)
    if deep:
        _check_audio_header(audio_file, sr, dur, pj)
    return audio_file, sr, dur


#: audio formats whose header libsndfile always reads: one it cannot read is corrupt
SNDFILE_SUFFIXES = (".wav", ".flac", ".ogg", ".aiff", ".aif")


def _check_audio_header(audio_file: Path, sr: int, dur: float, pj: Path) -> None:
    """Raise if the audio file's header disagrees with ``audio.sample_rate`` or says it
    lasts more than 0.5 s more or less than ``audio.duration_s``, or if a wav / flac /
    ogg / aiff file has no readable header (other formats: best-effort)."""
    import soundfile as sf

    try:
        info = sf.info(str(audio_file))
    except Exception as e:  # noqa: BLE001 - libsndfile's errors vary by format
        if audio_file.suffix.lower() in SNDFILE_SUFFIXES:
            why = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise CorpusError(audio_file, None, f"not a readable audio file ({why})") from None
        return  # mp3 / m4a on an old libsndfile: header check is best-effort
    if int(info.samplerate) != sr:
        raise CorpusError(
            pj, "audio.sample_rate", f"says {sr} Hz but {audio_file.name} is {info.samplerate} Hz"
        )
    real = info.frames / info.samplerate
    if abs(real - dur) > 0.5:
        raise CorpusError(
            pj, "audio.duration_s", f"says {dur:.2f} s but the file lasts {real:.2f} s"
        )


def _piece_motion_skeleton(
    minfo: Any,
    pj: Path,
    pdir: Path,
    pid: str,
    bt: np.ndarray,
    skels: dict[str, Skeleton],
    *,
    deep: bool,
) -> Skeleton | None:
    """The skeleton of a piece.json ``motion`` entry (None for ``"motion": null``), after
    checking the entry (and, if ``deep``, the motion file and its overlap with the bars)."""
    if minfo is None:
        return None
    if not isinstance(minfo, dict) or not isinstance(minfo.get("file"), str):
        raise CorpusError(pj, "motion.file", "must name the motion .npz (or set 'motion': null)")
    if "fps" not in minfo:
        raise CorpusError(pj, "motion.fps", "missing motion frame rate (frames per second)")
    fps = _num(minfo["fps"], pj, "motion.fps", positive=True)
    start_s = _num(minfo.get("start_s", 0.0), pj, "motion.start_s")
    sk = minfo.get("skeleton")
    if not isinstance(sk, str) or sk not in skels:
        raise CorpusError(
            pj,
            "motion.skeleton",
            f"unknown skeleton {sk!r}; corpus.json defines {sorted(skels)}",
        )
    skel = skels[sk]
    mf = confined(pdir, minfo["file"], pj, "motion.file")
    if not mf.is_file():
        raise CorpusError(mf, None, f"motion file named in {pj} (motion.file) not found")
    if deep:
        problem = motion_overlap_problem(bt, start_s, fps, _check_motion(mf, skel))
        if problem:
            raise CorpusError(pj, "motion.start_s", f"piece {pid!r}: {problem}")
    return skel


def _check_motion(mf: Path, skel: Skeleton) -> int:
    """Check a motion file against its skeleton; returns its number of frames."""
    arr = _load_npz(mf)
    for k in ("root_pos", "angles", "joint_names"):
        if k not in arr:
            raise CorpusError(mf, k, "missing array")
    names = [str(x) for x in arr["joint_names"]]
    unknown = [n for n in names if n not in skel.names]
    if unknown:
        raise CorpusError(mf, "joint_names", f"unknown skeleton joints {unknown[:5]}")
    if names != skel.names:
        raise CorpusError(mf, "joint_names", "joints must be listed in the skeleton's order")
    ang, rp = arr["angles"], arr["root_pos"]
    f = ang.shape[0] if ang.ndim else 0
    if ang.ndim != 3 or ang.shape[1:] != (skel.n_joints, 3):
        raise CorpusError(mf, "angles", f"must be (frames, {skel.n_joints}, 3), got {ang.shape}")
    if rp.shape != (f, 3):
        raise CorpusError(mf, "root_pos", f"must be ({f}, 3), got {rp.shape}")
    for k in ("angles", "root_pos", "positions"):
        if k in arr and not np.all(np.isfinite(arr[k])):
            bad = np.argwhere(~np.isfinite(arr[k]))[0]
            raise CorpusError(
                mf, k, f"contains NaN or inf (first at index {tuple(int(x) for x in bad)})"
            )
    if "positions" in arr and arr["positions"].shape != (f, skel.n_joints, 3):
        raise CorpusError(
            mf, "positions", f"must be ({f}, {skel.n_joints}, 3), got {arr['positions'].shape}"
        )
    return int(f)


# ----------------------------------------------------------------------------- writing


def save_npz(path: str | Path, arrays: dict[str, np.ndarray], *, compress: bool = True) -> None:
    """Write ``arrays`` as an ``.npz`` that :func:`numpy.load` reads, byte-identical for
    identical arrays: unlike :func:`numpy.savez_compressed` the zip entries carry a fixed
    timestamp (1980-01-01), so regenerated corpora compare equal file by file."""
    import io
    import zipfile

    comp = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, mode="w", compression=comp, allowZip64=True) as zf:
        for key, val in arrays.items():
            bio = io.BytesIO()
            np.lib.format.write_array(bio, np.asanyarray(val), allow_pickle=False)
            info = zipfile.ZipInfo(key + ".npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = comp
            info.external_attr = 0o644 << 16
            zf.writestr(info, bio.getvalue())


def write_corpus_json(
    corpus_dir: str | Path,
    name: str,
    piece_ids: list[str],
    skeletons: dict[str, Skeleton],
    ground_truth: dict[str, Any] | None = None,
) -> None:
    """Write ``corpus.json`` and the skeleton files of a corpus directory."""
    root = Path(corpus_dir)
    (root / "skeletons").mkdir(parents=True, exist_ok=True)
    sk = {}
    for n, s in skeletons.items():
        s.save(root / "skeletons" / f"{n}.json")
        sk[n] = f"skeletons/{n}.json"
    meta: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "name": name,
        "pieces": piece_ids,
        "skeletons": sk,
    }
    if ground_truth:
        meta["ground_truth"] = ground_truth
    (root / "corpus.json").write_text(json.dumps(meta, indent=1) + "\n", encoding="utf-8")


def write_piece(
    corpus_dir: str | Path,
    piece_id: str,
    *,
    meter: int,
    bar_times: np.ndarray,
    figures: list[tuple[str, int]],
    audio_file: str | None = None,
    sample_rate: int | None = None,
    duration_s: float | None = None,
    beats: np.ndarray | None = None,
    motion: Motion | None = None,
    skeleton_name: str | None = None,
    flags: list[str] | None = None,
    source: dict[str, Any] | None = None,
) -> Path:
    """Write ``pieces/<piece_id>/piece.json`` (+ ``motion.npz``). The audio file, if any,
    must already be in the piece directory under the name ``audio_file``."""
    pdir = Path(corpus_dir) / "pieces" / piece_id
    pdir.mkdir(parents=True, exist_ok=True)
    d: dict[str, Any] = {
        "id": piece_id,
        "meter": int(meter),
        "audio": None,
        "bars": [round(float(t), 6) for t in bar_times],
        "figures": [{"label": lab, "bars": int(n)} for lab, n in figures],
        "motion": None,
    }
    if audio_file is not None:
        d["audio"] = {
            "file": audio_file,
            "sample_rate": int(sample_rate),
            "duration_s": round(float(duration_s), 6),
        }
    if beats is not None:
        d["beats"] = [[round(float(t), 6), int(p)] for t, p in beats]
    if motion is not None:
        arrs = {
            "root_pos": motion.root_pos.astype(np.float32),
            "angles": motion.angles.astype(np.float32),
            "joint_names": np.array(motion.skeleton.names),
        }
        if motion.positions is not None:
            arrs["positions"] = motion.positions.astype(np.float32)
        save_npz(pdir / "motion.npz", arrs)
        d["motion"] = {
            "file": "motion.npz",
            "skeleton": skeleton_name,
            "fps": float(motion.fps),
            "start_s": round(float(motion.start_s), 6),
        }
    if flags:
        d["flags"] = list(flags)
    if source:
        d["source"] = source
    (pdir / "piece.json").write_text(json.dumps(d, indent=1) + "\n", encoding="utf-8")
    return pdir


def summarize(corpus: Corpus) -> dict[str, Any]:
    """Counts for ``l2d corpus check``: pieces, bars, figures, meters, durations."""
    n_bars = sum(p.n_bars for p in corpus.pieces)
    audio_s = sum(p.duration_s or 0.0 for p in corpus.pieces)
    motion_s = 0.0
    for p in corpus.pieces:
        if p.motion_info is not None:
            with np.load(p.dir / p.motion_info["file"], allow_pickle=False) as z:
                motion_s += z["angles"].shape[0] / float(p.motion_info["fps"])
    meters: dict[int, int] = {}
    for p in corpus.pieces:
        meters[p.meter] = meters.get(p.meter, 0) + 1
    counts: dict[str, int] = {}
    for p in corpus.pieces:
        for lab, _ in p.figures:
            counts[lab] = counts.get(lab, 0) + 1
    return {
        "name": corpus.name,
        "pieces": len(corpus.pieces),
        "pieces_with_audio": sum(p.has_audio for p in corpus.pieces),
        "pieces_with_motion": sum(p.has_motion for p in corpus.pieces),
        "bars": n_bars,
        "figure_instances": sum(len(p.figures) for p in corpus.pieces),
        "multi_bar_figures": sum(1 for p in corpus.pieces for _, n in p.figures if n > 1),
        "figures": len(counts),
        "figure_counts": dict(sorted(counts.items())),
        "meters": {str(k): v for k, v in sorted(meters.items())},
        "audio_seconds": round(audio_s, 3),
        "motion_seconds": round(motion_s, 3),
        "skeletons": {n: s.n_joints for n, s in corpus.skeletons.items()},
        "flags": {p.id: p.flags for p in corpus.pieces if p.flags},
    }
