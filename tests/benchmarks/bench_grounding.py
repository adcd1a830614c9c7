"""Benchmark: the cost of grounding one pose (what the live engine adds per output frame).

    python -m tests.benchmarks.bench_grounding [--frames 3000] [--json OUT.json]

Times :meth:`learn2dance.realtime.motion.grounding.Grounder.step` (FK, root height, contact
detection, two-bone IK with foot locking, root travel from the planted feet: the settings of
generated motion, ``generated_settings()``, as the live engine runs them) frame by frame on
the motion of a procedural demo piece (demo skeleton, 21 joints) lifted 20 cm and gliding,
so that every frame does the vertical correction and locks or fades feet; reports the mean,
median and 99th percentile per pose.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    import tempfile

    from learn2dance.offline.corpus.demo import generate_demo_corpus
    from learn2dance.offline.corpus.format import load_corpus
    from learn2dance.realtime.motion.grounding import Grounder, generated_settings

    with tempfile.TemporaryDirectory() as tmp:
        c = load_corpus(generate_demo_corpus(os.path.join(tmp, "c"), seed=0, n_pieces=1))
        m = c.pieces[0].load_motion()
    n = min(a.frames, m.root_pos.shape[0])
    root = m.root_pos[:n].copy()
    root[:, 1] += 20.0
    root[:, 2] += 25.0 * np.arange(n) / m.fps
    g = Grounder(m.skeleton, m.fps, generated_settings())
    for k in range(50):  # warm up
        g.step(root[k], m.angles[k])
    g.reset()
    dt = np.empty(n)
    load0 = os.getloadavg()
    for k in range(n):
        t0 = time.perf_counter()
        g.step(root[k], m.angles[k])
        dt[k] = time.perf_counter() - t0
    us = dt * 1e6
    res = {
        "frames": int(n),
        "joints": m.skeleton.n_joints,
        "mean_us": round(float(us.mean()), 1),
        "median_us": round(float(np.median(us)), 1),
        "p99_us": round(float(np.percentile(us, 99)), 1),
        "loadavg_before": [round(x, 2) for x in load0],
    }
    print(res)
    if a.json:
        from tests.benchmarks.record import figure, write

        figs = [
            figure("grounding per pose, mean", res["mean_us"], "us"),
            figure("grounding per pose, median", res["median_us"], "us"),
            figure("grounding per pose, 99th percentile", res["p99_us"], "us"),
        ]
        write(
            a.json,
            "tests.benchmarks.bench_grounding",
            "Grounding cost per pose (live path)",
            figs,
            res,
            argv,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
