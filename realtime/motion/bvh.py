"""Reading and writing standard BVH motion files (``.bvh`` and gzipped ``.bvh.gz``).

Conventions (see the glossary of :mod:`learn2dance.realtime.motion.kinematics`)
-----------------------------------------------------------------------
- A BVH ``CHANNELS`` line gives each joint's channels in file order, for example
  ``Xposition Yposition Zposition Zrotation Yrotation Xrotation`` for a 6-channel root and
  ``Zrotation Xrotation Yrotation`` for a 3-channel joint. The rotation channels, in the
  order they are listed, define the joint's Euler ``order`` (``"ZYX"``, ``"ZXY"``): the local
  rotation is ``R = R_first @ R_second @ R_third`` (intrinsic), which is what BVH means and
  what :func:`~learn2dance.realtime.motion.kinematics.forward_kinematics` computes.
- ``angles[f, j, k]`` is in **degrees**, about axis ``skeleton.orders[j][k]``.
- ``root_pos[f]`` is the root's translation channels, in the file's length unit (BVH
  has no unit field; CMU files such as ``../shared/data/cmu_salsa`` are in metres, most
  exporters write centimetres). The root's world position is ``root_pos + offset_root``.
- ``End Site`` blocks are kept in ``skeleton.end_sites`` (offset from their joint).
- BVH axes are whatever the exporter used; the CMU and most modern files are y up, as our
  glossary. Nothing is converted on reading.

Exact round trip: the raw channel values are kept in :attr:`BVHMotion.data` (F, C) with the
layout in :attr:`BVHMotion.channels`; :func:`write_bvh` writes every number with the
shortest repr that reads back to the same float64, so read -> write -> read is exact.

A joint whose rotation channels are not exactly three (0, 1 or 2 rotation channels) gets
order ``"ZXY"`` and zero for the missing angles; a non-root joint with position channels
keeps them in ``data`` (written back by :meth:`BVHMotion.save`), but forward kinematics uses
only its rest offset.
"""

from __future__ import annotations

import gzip
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from learn2dance.realtime.errors import CorpusError, ParameterError
from learn2dance.realtime.motion.kinematics import Skeleton, forward_kinematics

_POS = ("Xposition", "Yposition", "Zposition")
_ROT = ("Xrotation", "Yrotation", "Zrotation")
_VALID = set(_POS + _ROT)


@dataclass
class BVHMotion:
    """A BVH file in memory.

    Attributes
    ----------
    skeleton : joint hierarchy (names, parents, offsets, orders, end sites); ``units`` is
        ``"bvh"`` unless given (BVH files do not say their unit)
    frame_time : seconds per frame, exactly as in the file
    root_pos : (F, 3) root translation channels (zeros if the root has none)
    angles : (F, J, 3) degrees, per joint in ``skeleton.orders[j]``
    channels : per joint, the channel names in file order (raw layout)
    data : (F, C) the raw channel values in file order (C = total channels)
    """

    skeleton: Skeleton
    frame_time: float
    root_pos: np.ndarray
    angles: np.ndarray
    channels: list[list[str]]
    data: np.ndarray

    @property
    def fps(self) -> float:
        """Frames per second, ``1 / frame_time``."""
        return 1.0 / self.frame_time

    @property
    def n_frames(self) -> int:
        return int(self.data.shape[0])

    def positions(self) -> np.ndarray:
        """Global joint positions (F, J, 3) by forward kinematics, in the file's units."""
        return forward_kinematics(self.skeleton, self.root_pos, self.angles)[0]

    def save(self, path: str | Path) -> Path:
        """Write this motion back with its raw channel layout and values (exact round trip)."""
        return _write(path, self.skeleton, self.channels, self.data, self.frame_time)


# ----------------------------------------------------------------------------- reading


#: the most text read from one BVH file (after gunzip): a CMU take is a few MB, so this
#: stops a gzip bomb long before it fills the memory
MAX_BVH_BYTES = 256 * 2**20
#: joints nested inside each other, and joints in all (a human skeleton has ~10 and ~60)
MAX_DEPTH = 64
MAX_JOINTS = 1024
#: frame time range (s): 1000 down to 1 frames per second
FRAME_TIME_RANGE = (1e-3, 1.0)


def _read_text(path: Path) -> str:
    if not path.is_file():
        raise CorpusError(path, None, "BVH file not found")
    try:
        if path.suffix == ".gz":
            with gzip.open(path, "rb") as f:
                raw = f.read(MAX_BVH_BYTES + 1)
        else:
            if path.stat().st_size > MAX_BVH_BYTES:
                raise CorpusError(path, None, f"BVH larger than {MAX_BVH_BYTES >> 20} MB")
            raw = path.read_bytes()
    except (OSError, EOFError, gzip.BadGzipFile, zlib.error) as e:
        raise CorpusError(path, None, f"cannot read BVH ({type(e).__name__}: {e})") from e
    if len(raw) > MAX_BVH_BYTES:
        raise CorpusError(path, None, f"decompresses to more than {MAX_BVH_BYTES >> 20} MB")
    return raw.decode("utf-8", errors="replace")


def read_bvh(path: str | Path, *, units: str = "bvh") -> BVHMotion:
    """Read a BVH file (``.bvh`` or ``.bvh.gz``).

    Parameters
    ----------
    path : the file
    units : label stored in ``skeleton.units`` (BVH has no unit field; CMU files are metres)

    Raises :class:`~learn2dance.realtime.errors.CorpusError` naming the file and the
    section (``HIERARCHY``, ``MOTION``, a joint name) on malformed input.
    """
    p = Path(path)
    text = _read_text(p)
    head, sep, motion = text.partition("MOTION")
    if not sep:
        raise CorpusError(p, "MOTION", "no MOTION section")
    tok = head.split()
    if not tok or tok[0] != "HIERARCHY":
        raise CorpusError(p, "HIERARCHY", "file must start with HIERARCHY")
    h = _HierarchyParser(p, tok)
    h.parse()
    chans = h.chans
    frame_time, data = _read_motion(p, motion, sum(len(c) for c in chans))
    orders = []
    for cl in chans:
        rot = [c[0] for c in cl if c in _ROT]
        orders.append("".join(rot) if len(rot) == 3 and len(set(rot)) == 3 else "ZXY")
    try:
        skel = Skeleton(h.names, h.parents, np.array(h.offsets), orders, units, h.ends)
    except ParameterError as e:
        raise CorpusError(p, "HIERARCHY", str(e)) from e
    root_pos, angles = _split_channels(skel, chans, data)
    return BVHMotion(skel, frame_time, root_pos, angles, chans, data)


class _HierarchyParser:
    """The HIERARCHY section's tokens -> joint names, parents, offsets, channels and end
    sites; each ``_on_*`` method reads one statement at token ``i`` and returns the index
    after it."""

    def __init__(self, p: Path, tok: list[str]) -> None:
        self.p, self.tok = p, tok
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[list[float]] = []
        self.chans: list[list[str]] = []
        self.ends: dict[int, np.ndarray] = {}
        self.stack: list[int] = []  # joint index per open brace; -2 marks an End Site block
        self.pending: tuple[str, int] | None = None  # ("joint", idx) or ("end", parent)
        self.cur_end: list[float] | None = None

    def parse(self) -> None:
        p, tok = self.p, self.tok
        on = {
            "ROOT": self._on_joint,
            "JOINT": self._on_joint,
            "End": self._on_end_site,
            "{": self._on_open,
            "}": self._on_close,
            "OFFSET": self._on_offset,
            "CHANNELS": self._on_channels,
        }
        i = 1
        while i < len(tok):
            handler = on.get(tok[i])
            if handler is None:
                raise CorpusError(p, "HIERARCHY", f"unexpected token {tok[i]!r}")
            i = handler(i)
        if self.stack:
            raise CorpusError(p, "HIERARCHY", "unbalanced braces (missing '}')")
        if not self.names:
            raise CorpusError(p, "HIERARCHY", "no joints")

    def _num(self, k: int, what: str) -> float:
        try:
            return float(self.tok[k])
        except (IndexError, ValueError):
            raise CorpusError(
                self.p, what, f"expected a number, got {self.tok[k : k + 1]}"
            ) from None

    def _on_joint(self, i: int) -> int:
        p, tok, t, stack = self.p, self.tok, self.tok[i], self.stack
        if i + 1 >= len(tok):
            raise CorpusError(p, "HIERARCHY", f"{t} without a name")
        if t == "ROOT" and self.names:
            raise CorpusError(p, "HIERARCHY", "only one ROOT is supported")
        par = stack[-1] if stack else -1
        if t == "JOINT" and (par < 0):
            raise CorpusError(p, tok[i + 1], "JOINT outside a ROOT/JOINT block")
        if len(self.names) >= MAX_JOINTS:
            raise CorpusError(p, "HIERARCHY", f"more than {MAX_JOINTS} joints")
        self.names.append(tok[i + 1])
        self.parents.append(par)
        self.offsets.append([0.0, 0.0, 0.0])
        self.chans.append([])
        self.pending = ("joint", len(self.names) - 1)
        return i + 2

    def _on_end_site(self, i: int) -> int:
        p, tok, stack = self.p, self.tok, self.stack
        if i + 1 >= len(tok) or tok[i + 1] != "Site":
            raise CorpusError(p, "HIERARCHY", "expected 'End Site'")
        if not stack or stack[-1] < 0:
            raise CorpusError(p, "End Site", "End Site outside a joint")
        self.pending = ("end", stack[-1])
        self.cur_end = [0.0, 0.0, 0.0]
        return i + 2

    def _on_open(self, i: int) -> int:
        if self.pending is None:
            raise CorpusError(self.p, "HIERARCHY", "unexpected '{'")
        if len(self.stack) >= MAX_DEPTH:
            raise CorpusError(self.p, "HIERARCHY", f"joints nested deeper than {MAX_DEPTH}")
        self.stack.append(self.pending[1] if self.pending[0] == "joint" else -2)
        self.pending = None
        return i + 1

    def _on_close(self, i: int) -> int:
        stack = self.stack
        if not stack:
            raise CorpusError(self.p, "HIERARCHY", "unbalanced '}'")
        top = stack.pop()
        if top == -2 and self.cur_end is not None:
            self.ends[stack[-1]] = np.array(self.cur_end)
            self.cur_end = None
        return i + 1

    def _on_offset(self, i: int) -> int:
        stack = self.stack
        if not stack:
            raise CorpusError(self.p, "OFFSET", "OFFSET outside a block")
        where = self.names[stack[-1]] if stack[-1] >= 0 else "End Site"
        v = [
            self._num(i + 1, f"{where}.OFFSET"),
            self._num(i + 2, f"{where}.OFFSET"),
            self._num(i + 3, f"{where}.OFFSET"),
        ]
        if stack[-1] == -2:
            self.cur_end = v
        else:
            self.offsets[stack[-1]] = v
        return i + 4

    def _on_channels(self, i: int) -> int:
        p, tok, stack = self.p, self.tok, self.stack
        if not stack or stack[-1] < 0:
            raise CorpusError(p, "CHANNELS", "CHANNELS outside a joint")
        j = stack[-1]
        try:
            n = int(tok[i + 1])
        except (IndexError, ValueError):
            raise CorpusError(p, f"{self.names[j]}.CHANNELS", "expected a channel count") from None
        cl = tok[i + 2 : i + 2 + n]
        bad = [c for c in cl if c not in _VALID]
        if len(cl) != n or bad:
            raise CorpusError(
                p, f"{self.names[j]}.CHANNELS", f"expected {n} of {sorted(_VALID)}, got {cl}"
            )
        self.chans[j] = list(cl)
        return i + 2 + n


def _read_motion(p: Path, motion: str, n_ch: int) -> tuple[float, np.ndarray]:
    """The MOTION section (after the keyword) -> (frame time s, data (F, n_ch))."""
    lines = motion.strip().splitlines()
    if len(lines) < 2:
        raise CorpusError(p, "MOTION", "missing Frames / Frame Time lines")
    try:
        k, v = lines[0].split(":", 1)
        if k.strip() != "Frames":
            raise ValueError
        n_frames = int(v)
        k, v = lines[1].split(":", 1)
        if k.strip() != "Frame Time":
            raise ValueError
        frame_time = float(v)
    except ValueError:
        raise CorpusError(p, "MOTION", "expected 'Frames: N' and 'Frame Time: T' lines") from None
    lo, hi = FRAME_TIME_RANGE
    if n_frames < 0 or not lo <= frame_time <= hi:
        raise CorpusError(
            p,
            "Frame Time",
            f"must be {lo:g}..{hi:g} s (1000 to 1 frames per second) with Frames >= 0, got "
            f"{frame_time:g} s",
        )
    body = " ".join(lines[2:])
    try:
        vals = np.array(body.split(), dtype=float)
    except ValueError as e:
        raise CorpusError(p, "MOTION", f"non-numeric frame data ({e})") from None
    if not np.all(np.isfinite(vals)):
        k = int(np.flatnonzero(~np.isfinite(vals))[0])
        raise CorpusError(
            p, "MOTION", f"frame {k // max(n_ch, 1)}, channel {k % max(n_ch, 1)}: {vals[k]}"
        )
    if vals.size != n_frames * n_ch:
        raise CorpusError(
            p,
            "Frames",
            f"{n_frames} frames x {n_ch} channels = {n_frames * n_ch} values expected, "
            f"found {vals.size}",
        )
    return frame_time, vals.reshape(n_frames, n_ch)


def _split_channels(
    skel: Skeleton, chans: list[list[str]], data: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    f = data.shape[0]
    root_pos = np.zeros((f, 3))
    angles = np.zeros((f, skel.n_joints, 3))
    col = 0
    for j, cl in enumerate(chans):
        for c in cl:
            if c in _POS:
                if j == 0:
                    root_pos[:, _POS.index(c)] = data[:, col]
            else:
                k = skel.orders[j].find(c[0])
                if k >= 0:
                    angles[:, j, k] = data[:, col]
            col += 1
    return root_pos, angles


# ----------------------------------------------------------------------------- writing


def standard_channels(skeleton: Skeleton) -> list[list[str]]:
    """Standard layout: root ``Xposition Yposition Zposition`` + its 3 rotations, every other
    joint its 3 rotations, each in the joint's ``order``."""
    out = []
    for j, o in enumerate(skeleton.orders):
        rot = [f"{c}rotation" for c in o]
        out.append(list(_POS) + rot if j == 0 else rot)
    return out


def write_bvh(
    path: str | Path,
    skeleton: Skeleton,
    root_pos: np.ndarray,
    angles: np.ndarray,
    fps: float,
    *,
    channels: list[list[str]] | None = None,
    frame_time: float | None = None,
) -> Path:
    """Write a BVH file (gzipped if ``path`` ends in ``.gz``).

    Parameters
    ----------
    skeleton : hierarchy; offsets written as given (in the skeleton's units)
    root_pos : (F, 3) root translation
    angles : (F, J, 3) degrees in each joint's ``order``
    fps : frames per second (``Frame Time = 1 / fps``) unless ``frame_time`` (s) is given
    channels : per-joint channel layout (default :func:`standard_channels`); position
        channels of non-root joints are written as zeros
    frame_time : exact seconds per frame to write (overrides ``fps``)

    Numbers are written with the shortest repr that reads back to the same float64.
    """
    rp = np.asarray(root_pos, float).reshape(-1, 3)
    ang = np.asarray(angles, float)
    if ang.ndim != 3 or ang.shape[1:] != (skeleton.n_joints, 3) or ang.shape[0] != rp.shape[0]:
        raise ParameterError(
            f"write_bvh: angles must be (F, {skeleton.n_joints}, 3) and root_pos (F, 3) with the "
            f"same F; got {ang.shape} and {rp.shape}"
        )
    if not np.all(np.isfinite(ang)) or not np.all(np.isfinite(rp)):
        raise ParameterError("write_bvh: angles and root_pos must be finite")
    if frame_time is None:
        if not fps > 0:
            raise ParameterError(f"write_bvh: fps must be > 0, got {fps}")
        frame_time = 1.0 / float(fps)
    chans = channels if channels is not None else standard_channels(skeleton)
    if len(chans) != skeleton.n_joints:
        raise ParameterError("write_bvh: channels must have one list per joint")
    cols = []
    for j, cl in enumerate(chans):
        for c in cl:
            if c in _POS:
                cols.append(rp[:, _POS.index(c)] if j == 0 else np.zeros(rp.shape[0]))
            elif c in _ROT:
                k = skeleton.orders[j].find(c[0])
                if k < 0:
                    raise ParameterError(
                        f"write_bvh: joint {skeleton.names[j]!r} channel {c} not in its order "
                        f"{skeleton.orders[j]}"
                    )
                cols.append(ang[:, j, k])
            else:
                raise ParameterError(f"write_bvh: unknown channel {c!r}")
    data = np.stack(cols, axis=1) if cols else np.zeros((rp.shape[0], 0))
    return _write(path, skeleton, chans, data, float(frame_time))


def _fmt(x: float) -> str:
    r = repr(x)
    return r[:-2] if r.endswith(".0") else r


def _write(
    path: str | Path,
    skel: Skeleton,
    chans: list[list[str]],
    data: np.ndarray,
    frame_time: float,
) -> Path:
    p = Path(path)
    out: list[str] = ["HIERARCHY"]

    def block(j: int, depth: int) -> None:
        ind = "\t" * depth
        kw = "ROOT" if j == 0 else "JOINT"
        out.append(f"{ind}{kw} {skel.names[j]}")
        out.append(f"{ind}{{")
        off = " ".join(_fmt(float(v)) for v in skel.offsets[j])
        out.append(f"{ind}\tOFFSET {off}")
        if chans[j]:
            out.append(f"{ind}\tCHANNELS {len(chans[j])} {' '.join(chans[j])}")
        kids = skel.children(j)
        for c in kids:
            block(c, depth + 1)
        if j in skel.end_sites or not kids:
            es = skel.end_sites.get(j, np.zeros(3))
            out.append(f"{ind}\tEnd Site")
            out.append(f"{ind}\t{{")
            out.append(f"{ind}\t\tOFFSET {' '.join(_fmt(float(v)) for v in es)}")
            out.append(f"{ind}\t}}")
        out.append(f"{ind}}}")

    block(0, 0)
    out.append("MOTION")
    out.append(f"Frames: {data.shape[0]}")
    out.append(f"Frame Time: {_fmt(float(frame_time))}")
    for row in data.tolist():
        out.append(" ".join(map(_fmt, row)))
    text = "\n".join(out) + "\n"
    p.parent.mkdir(parents=True, exist_ok=True)
    if p.suffix == ".gz":
        with gzip.open(p, "wt", encoding="utf-8") as f:
            f.write(text)
    else:
        p.write_text(text, encoding="utf-8")
    return p
