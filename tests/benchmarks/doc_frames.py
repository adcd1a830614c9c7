"""Side-by-side frames for the docs: the same dance before and after grounding, or drawn
with two avatars.

    python -m tests.benchmarks.doc_frames LEFT.bvh RIGHT.bvh --times 20,40
        [--avatars capsules,capsules] [--out docs/images/grounding_before_after.png]
        [--size 480x400]

Renders each BVH with the built-in renderer (headless EGL, no HUD) with the floor at y = 0
(the floor the grounding stands the dancer on; the renderer's default would put the floor
under the first pose) at each time (s), LEFT on the left with the first of ``--avatars``,
RIGHT on the right with the second, a row per time, and writes one PNG. The docs use the
BVHs of ``tests.benchmarks.eval_waltz_motion`` (held-out Waltz songs through ``l2d synth``
with ``--no-ground`` and without) and the same BVH twice with ``--avatars capsules,default``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def render_frames(
    bvh: Path, times: list[float], size: tuple[int, int], avatar: str = "capsules"
) -> list[np.ndarray]:
    """Frames (H, W, 3) of ``bvh`` at ``times`` (s), floor at y = 0, no HUD."""
    from learn2dance.realtime.motion.bvh import read_bvh
    from learn2dance.realtime.outputs.avatar_choice import load_choice
    from learn2dance.realtime.outputs.gl_backends import HeadlessBackend

    model = load_choice(avatar)
    m = read_bvh(bvh, units="cm")
    be = HeadlessBackend(size, samples=4)
    try:
        out = []
        for t in times:
            r = be.renderer(m.skeleton, hud=False, floor_y=0.0, avatar=model)
            k = min(int(round(t / m.frame_time)), m.root_pos.shape[0] - 1)
            for j in range(max(0, k - 60), k + 1):  # let the follow camera settle
                r.set_pose(m.root_pos[j], m.angles[j], j * m.frame_time)
            out.append(be.render(r).copy())
            r.release()
        return out
    finally:
        be.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("before", type=Path)
    ap.add_argument("after", type=Path)
    ap.add_argument("--times", default="20,40", help="comma-separated times (s)")
    ap.add_argument("--out", type=Path, default=Path("docs/images/grounding_before_after.png"))
    ap.add_argument("--size", default="480x400", help="WxH of each frame")
    ap.add_argument("--avatars", default="capsules,capsules", help="LEFT,RIGHT avatars")
    a = ap.parse_args(argv)
    from PIL import Image

    w, h = (int(x) for x in a.size.lower().split("x"))
    times = [float(x) for x in a.times.split(",")]
    av_left, av_right = a.avatars.split(",")
    left = render_frames(a.before, times, (w, h), av_left)
    right = render_frames(a.after, times, (w, h), av_right)
    gap = np.full((h, 8, 3), 255, np.uint8)
    rows = [np.concatenate([lf, gap, rf], axis=1) for lf, rf in zip(left, right, strict=True)]
    img = np.concatenate(
        [np.concatenate([r, np.full((8, r.shape[1], 3), 255, np.uint8)]) for r in rows]
    )
    a.out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img[:-8]).save(a.out, optimize=True)
    print(f"wrote {a.out} ({img.shape[1]}x{img.shape[0] - 8})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
