"""Cost of the show's outputs per pose frame: the VMC solve + encoding, the OSC encoding,
and both sinks' ``on_frame`` with the UDP sends to loopback receivers.

Skeletons: the demo corpus skeleton (21 joints, 21 VMC bones) and, when
``../shared/data`` is there, the 43-joint CMU salsa BVH skeleton. Poses: ``--frames``
frames of a dance-like motion. Each case reports the median over ``--repeats`` timed
passes of microseconds per frame (``time.perf_counter``; one thread), beside the
reference path (forward kinematics and rotation matrices, message by message: what
the sinks did before) so the speed-up is measured on the same machine. Target (issue
21): <= 0.1 ms per frame for 21 bones (VMC solve + encoding).

    python -m tests.benchmarks.bench_outputs [--frames 2000] [--repeats 5] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("L2D_SHARED_DATA", REPO.parent / "shared" / "data"))


def _skeletons() -> list[tuple[str, object, np.ndarray, np.ndarray]]:
    from learn2dance.offline.corpus.demo import demo_skeleton
    from tests.support.render import dance_pose

    skel = demo_skeleton()
    poses = [dance_pose(skel, k / 97) for k in range(97)]
    out = [
        ("demo (21 joints)", skel, np.array([p[0] for p in poses]), np.array([p[1] for p in poses]))
    ]
    bvh = DATA / "cmu_salsa" / "60_01_scaled.bvh.gz"
    if bvh.is_file():
        from learn2dance.realtime.motion.bvh import read_bvh

        mot = read_bvh(bvh)
        out.append(
            ("CMU salsa BVH (43 joints)", mot.skeleton, mot.root_pos[:500], mot.angles[:500])
        )
    return out


def _time(fn, roots: np.ndarray, angles: np.ndarray, frames: int, repeats: int) -> float:
    """Median over ``repeats`` passes of microseconds per call of fn(i, root, angles)."""
    n = len(roots)
    # fresh arrays per frame, as the engine makes them
    args = [(i, roots[i % n].copy(), angles[i % n].copy()) for i in range(frames)]
    per = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for a in args:
            fn(*a)
        per.append((time.perf_counter() - t0) / frames * 1e6)
    return float(np.median(per))


def _reference_vmc(ret, t, root, ang) -> bytes:
    from learn2dance.realtime.outputs.osc import osc_bundle
    from learn2dance.realtime.outputs.vmc import bone_message, ok_message, root_message
    from learn2dance.realtime.outputs.vmc import time_message as vmc_time

    rp, rq, names, lp, lq = ret.solve_reference(root, ang)
    msgs = [ok_message(1), vmc_time(t), root_message(rp, rq)]
    msgs += [bone_message(n, p, q) for n, p, q in zip(names, lp, lq, strict=True)]
    return osc_bundle(msgs)


def measure(skel, roots, angles, frames: int, repeats: int) -> dict:
    """The cases of one skeleton (microseconds per frame)."""
    from learn2dance.realtime.engine.sinks import PoseFrame, ShowInfo
    from learn2dance.realtime.outputs.humanoid import metres_per_unit
    from learn2dance.realtime.outputs.osc import OscPoseEncoder, OscSink, frame_bundle
    from learn2dance.realtime.outputs.vmc import VmcEncoder, VmcRetarget, VmcSink

    mpu = metres_per_unit(skel)
    ret = VmcRetarget(skel)
    venc, oenc = VmcEncoder(ret), OscPoseEncoder(skel, mpu)
    out = {"vmc_bones": len(ret.names), "vmc_datagrams_per_frame": venc.packed.n_datagrams}
    out["vmc_encode_us"] = _time(
        lambda i, r, a: venc.datagrams(i / 60, r, a), roots, angles, frames, repeats
    )
    out["osc_encode_us"] = _time(
        lambda i, r, a: oenc.datagrams(i, i / 60, r, a), roots, angles, frames, repeats
    )
    n_ref = max(50, frames // 10)
    out["vmc_reference_us"] = _time(
        lambda i, r, a: _reference_vmc(ret, i / 60, r, a), roots, angles, n_ref, repeats
    )
    out["osc_reference_us"] = _time(
        lambda i, r, a: frame_bundle(skel, PoseFrame(i, i / 60, r, a), mpu),
        roots,
        angles,
        n_ref,
        repeats,
    )
    recv = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    for s in recv:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 24)
        s.bind(("127.0.0.1", 0))
    osc = OscSink([recv[0].getsockname()], skeleton_every_s=0)
    vmc = VmcSink([recv[1].getsockname()])
    info = ShowInfo(skeleton=skel, fps=60.0, labels=[])
    osc.start(info)
    vmc.start(info)

    def both(i, r, a):
        fr = PoseFrame(i, i / 60, r, a)
        osc.on_frame(fr)
        vmc.on_frame(fr)

    out["both_sinks_with_sends_us"] = _time(both, roots, angles, frames, repeats)
    out["received_max_bytes"] = max(_drain(s) for s in recv)
    for x in (osc, vmc, *recv):
        x.close()
    return out


def _drain(s: socket.socket) -> int:
    s.setblocking(False)
    biggest = 0
    while True:
        try:
            biggest = max(biggest, len(s.recv(65536)))
        except BlockingIOError:
            return biggest


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = {}
    for name, skel, roots, angles in _skeletons():
        rows[name] = measure(skel, roots, angles, args.frames, args.repeats)
        print(name, json.dumps(rows[name]), flush=True)
    load = os.getloadavg()
    print("load", load)
    if args.json:
        from tests.benchmarks.record import figure, write

        figs = []
        for name, r in rows.items():
            figs += [
                figure(
                    f"[{name}] VMC solve + encoding per frame ({r['vmc_bones']} bones)",
                    r["vmc_encode_us"],
                    "us",
                ),
                figure(
                    f"[{name}] ... the reference (FK + matrices, message by message)",
                    r["vmc_reference_us"],
                    "us",
                ),
                figure(f"[{name}] OSC /l2d encoding per frame", r["osc_encode_us"], "us"),
                figure(f"[{name}] ... the reference", r["osc_reference_us"], "us"),
                figure(
                    f"[{name}] OSC + VMC sinks per frame, with the UDP sends",
                    r["both_sinks_with_sends_us"],
                    "us",
                ),
                figure(
                    f"[{name}] VMC datagrams per frame, largest datagram",
                    f"{r['vmc_datagrams_per_frame']}, {r['received_max_bytes']} bytes",
                ),
            ]
        write(
            args.json,
            "tests.benchmarks.bench_outputs",
            "Output encoding cost",
            figs,
            {"cases": rows, "load_average": load},
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
