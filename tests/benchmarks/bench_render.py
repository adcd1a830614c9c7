"""Benchmark: headless avatar rendering speed (EGL; Mesa llvmpipe on a CPU-only box).

Renders N frames of a moving dancer at the given size, reading every frame back to a
numpy image (what the video path does), and reports frames per second (wall clock, and
over the fastest 100 consecutive frames: less sensitive to load spikes),
CPU milliseconds per frame (all threads of this process, llvmpipe's included: a
load-independent measure of the work), the load average (other processes share the
CPU), and the GL renderer. With --encode it also writes an .mp4 and reports that rate.

    python -m tests.benchmarks.bench_render --size 1280x720 --frames 600
    python -m tests.benchmarks.bench_render --skeleton cmu   # real CMU BVH
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def _cpu() -> float:
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--size", default="1280x720", help="WxH pixels (default 1280x720)")
    ap.add_argument("--frames", type=int, default=600, help="frames to time (default 600)")
    ap.add_argument("--warmup", type=int, default=30, help="untimed frames first (default 30)")
    ap.add_argument(
        "--skeleton",
        choices=["procedural", "cmu"],
        default="procedural",
        help="hand-built 20-joint humanoid, or a real CMU salsa BVH (42 joints) from "
        "../shared/data/cmu_salsa (default procedural)",
    )
    ap.add_argument("--no-hud", action="store_true", help="without the HUD")
    ap.add_argument(
        "--avatar",
        default="default",
        help="the body: default (the skinned character, what l2d render / live / demo "
        "show), capsules, or a .glb/.vrm",
    )
    ap.add_argument(
        "--two-sided",
        action="store_true",
        help="draw the avatar's back faces too (what a doubleSided material costs; the "
        "default character is single-sided)",
    )
    ap.add_argument("--encode", metavar="OUT.mp4", help="also encode the frames to this .mp4")
    ap.add_argument("--json", metavar="FILE", help="write the result as JSON here too")
    return ap.parse_args(argv)


def load_motion(skeleton: str) -> tuple:
    """(skeleton, root positions, joint angles) of the dancer to render."""
    if skeleton == "cmu":
        from learn2dance.realtime.motion.bvh import read_bvh

        data = Path(
            os.environ.get(
                "L2D_SHARED_DATA", Path(__file__).resolve().parents[3] / "shared" / "data"
            )
        )
        mot = read_bvh(data / "cmu_salsa" / "60_01_scaled.bvh.gz")
        return mot.skeleton, mot.root_pos[::2], mot.angles[::2]
    from tests.support.render import dance_pose, humanoid_skeleton

    skel = humanoid_skeleton()
    poses = [dance_pose(skel, i / 60) for i in range(240)]
    return skel, np.array([p[0] for p in poses]), np.array([p[1] for p in poses])


def time_frames(frame: Any, warmup: int, n: int, ctx: Any) -> tuple[float, float, float]:
    """Render ``warmup`` untimed frames, then ``n`` timed ones: (wall s, fastest 100
    consecutive frames s, CPU s)."""
    for i in range(warmup):
        frame(i)
    ctx.finish()
    t0, c0 = time.perf_counter(), _cpu()
    stamps = np.empty(n + 1)
    stamps[0] = t0
    for i in range(n):
        frame(warmup + i)
        stamps[i + 1] = time.perf_counter()
    wall = time.perf_counter() - t0
    win = min(100, n)
    best = float(np.min(stamps[win:] - stamps[:-win])) if n >= win else wall
    return wall, best, _cpu() - c0


def write_record(args: argparse.Namespace, res: dict) -> None:
    from tests.benchmarks.record import figure, write

    tag = f"{res['size']}, {res['skeleton']} skeleton ({res['joints']} joints)"
    tag += ", HUD" if res["hud"] else ", no HUD"
    tag += ", H.264 encoding" if res["encode"] else ""
    tag += "" if args.avatar == "capsules" else f", avatar {args.avatar}"
    tag += ", two-sided" if res["avatar_two_sided"] else ""
    main_case = (
        res["skeleton"] == "procedural"
        and not res["encode"]
        and args.avatar == "default"
        and not args.two_sided
    )
    figs = [
        figure(f"frames per second ({tag}, {res['renderer']})", res["fps"], readme=main_case),
        figure("frames per second, fastest 100 frames", res["fps_best_100"]),
        figure("wall time per frame", res["ms_per_frame"], "ms"),
        figure("CPU time per frame", res["cpu_ms_per_frame"], "ms"),
    ]
    title = "Avatar rendering" + ("" if args.avatar == "capsules" else f" ({args.avatar} avatar)")
    write(args.json, "tests.benchmarks.bench_render", title, figs, res)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo
    from learn2dance.realtime.outputs.avatar_choice import load_choice
    from learn2dance.realtime.outputs.gl_backends import HeadlessBackend

    w, h = (int(v) for v in args.size.split("x"))
    skel, roots, angs = load_motion(args.skeleton)
    load0 = os.getloadavg()
    t_ctx = time.perf_counter()
    be = HeadlessBackend((w, h))
    avatar = load_choice(args.avatar)
    if avatar is not None and args.two_sided:
        avatar.double_sided = True
    r = be.renderer(skel, hud=not args.no_hud, avatar=avatar)
    setup_s = time.perf_counter() - t_ctx
    bar = BarInfo(0, 0.0, 2.0, "W-22-1", "W-18-1", tempo_bpm=90.0, meter=3)
    r.hud.on_bar(bar)
    writer = None
    if args.encode:
        from learn2dance.realtime.outputs.video import VideoWriter

        writer = VideoWriter(args.encode, (w, h), 60.0)

    def frame(i: int) -> None:
        t = i / 60.0
        if i % 40 == 0:
            r.hud.on_beat(BeatInfo(index=i // 40, t=t, position=(i // 40) % 3 + 1, tempo_bpm=90.0))
        r.hud.t = t
        r.hud.bar_phase = (t / 2.0) % 1.0
        k = i % len(angs)
        r.set_pose(roots[k], angs[k], t)
        img = be.render(r)
        if writer is not None:
            writer.write(img)

    wall, best, cpu = time_frames(frame, args.warmup, args.frames, be.ctx)
    if writer is not None:
        writer.close()
    res = {
        "size": f"{w}x{h}",
        "skeleton": args.skeleton,
        "joints": skel.n_joints,
        "capsules": len(r.body.parts),
        "avatar": args.avatar,
        "avatar_triangles": 0 if r.skin is None else len(r.skin.model.indices) // 3,
        "avatar_two_sided": r.skin is not None and r.skin.model.double_sided,
        "hud": not args.no_hud,
        "encode": bool(args.encode),
        "frames": args.frames,
        "fps": round(args.frames / wall, 1),
        "fps_best_100": round(min(100, args.frames) / best, 1),  # fastest 100 frames
        "ms_per_frame": round(1000 * wall / args.frames, 2),
        "cpu_ms_per_frame": round(1000 * cpu / args.frames, 2),
        "setup_s": round(setup_s, 2),
        "renderer": be.ctx.info.get("GL_RENDERER", "?"),
        "cpus": os.cpu_count(),
        "loadavg_before": [round(x, 2) for x in load0],
        "loadavg_after": [round(x, 2) for x in os.getloadavg()],
    }
    be.close()
    print(json.dumps(res))
    if args.json:
        write_record(args, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
