"""Record the live pose stream and write it as a BVH file at close.

Uses :func:`learn2dance.realtime.motion.bvh.write_bvh` (standard channel layout, exact number
formatting). Frames are stored as they arrive (preallocated chunks, no per-frame file
I/O), at the show's pose rate; ``max_frames`` bounds memory for very long shows (older
frames are kept, newer ones dropped and counted).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from learn2dance.realtime.engine.sinks import PoseFrame, ShowInfo, Sink
from learn2dance.realtime.errors import ParameterError


class BvhRecorderSink(Sink):
    """Collects every :class:`~.sinks.PoseFrame` and writes ``path`` (BVH) on close.

    Parameters
    ----------
    path : output .bvh (or .bvh.gz)
    fps : frame rate written to the file; default: the show's pose rate
    max_frames : stop recording after this many frames (default 1 h at 60 Hz)
    """

    name = "bvh"

    def __init__(
        self, path: str | Path, *, fps: float | None = None, max_frames: int = 216_000
    ) -> None:
        self.path = Path(path)
        self.fps = fps
        self.max_frames = int(max_frames)
        self.skeleton = None
        self._root: np.ndarray | None = None
        self._ang: np.ndarray | None = None
        self.n = 0
        self.dropped = 0
        self.written: Path | None = None

    def start(self, info: ShowInfo) -> None:
        self.skeleton = info.skeleton
        self.fps = float(self.fps or info.fps)
        if not self.fps > 0:
            raise ParameterError(f"BVH recorder: fps must be > 0, got {self.fps}")
        cap = min(4096, self.max_frames)
        self._root = np.zeros((cap, 3))
        self._ang = np.zeros((cap, info.skeleton.n_joints, 3))
        self.n = 0

    def on_frame(self, frame: PoseFrame) -> None:
        if self._root is None:
            raise ParameterError("BvhRecorderSink.on_frame before start()")
        if self.n >= self.max_frames:
            self.dropped += 1
            return
        if self.n == self._root.shape[0]:
            grow = min(self.max_frames, 2 * self.n)
            self._root = np.resize(self._root, (grow, 3))
            self._ang = np.resize(self._ang, (grow,) + self._ang.shape[1:])
        self._root[self.n] = frame.root_pos
        self._ang[self.n] = frame.angles
        self.n += 1

    def close(self) -> None:
        if self.skeleton is None or self.n == 0 or self.written is not None:
            return
        from learn2dance.realtime.motion.bvh import write_bvh

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.written = write_bvh(
            self.path, self.skeleton, self._root[: self.n], self._ang[: self.n], self.fps
        )

    def stats(self) -> dict:
        return {
            "bvh_frames": self.n,
            "bvh_dropped": self.dropped,
            "bvh_path": None if self.written is None else str(self.written),
        }
