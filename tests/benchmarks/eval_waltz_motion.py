"""Grounding and motion quality on held-out Waltz songs, end to end through the commands.

    python -m tests.benchmarks.eval_waltz_motion CORPUS_DIR --out build/bench/waltz_motion
        [--test-every 4] [--no-ground] [--mode best|likely|exchangeable]
        [--json tests/benchmarks/results/eval_waltz_motion.json]

CORPUS_DIR is an imported Waltz corpus (``l2d corpus ballroom ../shared/data/ballroom W
--dance W``; with ``--no-ground`` the import should be ``--no-ground`` too: the state
before grounding). Every ``--test-every``-th piece with music and motion (sorted by id) is
held out; ``l2d train`` trains a model on the others; ``l2d synth`` (tracked bars,
decoded figures, as a user runs it) dances each held-out song into a BVH, which is read
back with the independent ``bvh`` package and put through its own forward kinematics
(scipy rotations, not ours). The generated motion is scored against the held-out real
motion with :mod:`learn2dance.offline.evaluation.dance_metrics` (music beats: the piece's
beats from the import) over the span of the real motion (the labelled choreography; the
song around it is danced too but has no reference); the real-vs-real floor splits all
real Waltz pieces in two halves.

Targets (issue 22): lowest foot height median <= 1 cm and p90 <= 3 cm outside jumps;
foot skating <= the real data's; BAS >= 0.24 with <= 1.5 kinematic beats per music beat;
FID_k(generated, real) <= 2 x the real-vs-real floor.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")

from learn2dance.realtime.choreography.online_decoder import MODES  # noqa: E402


def read_bvh_positions(path: Path) -> tuple[np.ndarray, list[str], list[int], np.ndarray, float]:
    """Joint positions (F, J, 3) of a BVH by the ``bvh`` package and scipy's rotations:
    (positions, names, parents, offsets, fps)."""
    from bvh import Bvh
    from scipy.spatial.transform import Rotation

    doc = Bvh(path.read_text(encoding="utf-8"))
    names = doc.get_joints_names()
    parents = [names.index(doc.joint_parent(n).name) if doc.joint_parent(n) else -1 for n in names]
    offsets = np.array([doc.joint_offset(n) for n in names], float)
    f = doc.nframes
    gpos = np.zeros((f, len(names), 3))
    grot: list[Rotation] = []
    for j, n in enumerate(names):
        ch = doc.joint_channels(n)
        vals = np.array(doc.frames_joint_channels(n, ch), float).reshape(f, len(ch))
        rot_ch = [c for c in ch if c.endswith("rotation")]
        order = "".join(c[0].upper() for c in rot_ch)
        ang = vals[:, [ch.index(c) for c in rot_ch]]
        local = Rotation.from_euler(order, ang, degrees=True)  # upper case: intrinsic
        if parents[j] < 0:
            trans = vals[:, [ch.index(c) for c in ("Xposition", "Yposition", "Zposition")]]
            gpos[:, j] = trans + offsets[j]
            grot.append(local)
        else:
            p = parents[j]
            gpos[:, j] = gpos[:, p] + grot[p].apply(offsets[j])
            grot.append(grot[p] * local)
    return gpos, names, parents, offsets, 1.0 / doc.frame_time


def _skeleton(names: list[str], parents: list[int], offsets: np.ndarray):  # noqa: ANN202
    from learn2dance.realtime.motion.kinematics import Skeleton

    return Skeleton(names, parents, offsets, ["ZXY"] * len(names), "cm")


def _run(argv: list[str]) -> None:
    from learn2dance.realtime.cli.main import main

    rc = main(argv)
    if rc != 0:
        raise SystemExit(f"l2d {' '.join(argv)} failed ({rc})")


def _check_targets(rep: dict) -> dict:
    g, r = rep["generated"], rep["real"]
    return {
        "lowest_foot_median_le_1cm": g["lowest_foot_median_cm"] <= 1.0,
        "lowest_foot_p90_le_3cm": g["lowest_foot_p90_cm"] <= 3.0,
        "foot_skating_le_real": g["foot_skating"] <= r["foot_skating"],
        "bas_ge_0.24": g["bas"] >= 0.24,
        "kin_beats_per_beat_le_1.5": g["kin_beats_per_beat"] <= 1.5,
        "fid_k_le_2x_floor": rep["distribution"]["fid_k"] <= 2 * rep["real_vs_real"]["fid_k"],
    }


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("corpus")
    ap.add_argument("--out", default="build/bench/waltz_motion", help="work directory")
    ap.add_argument("--test-every", type=int, default=4, help="hold out every N-th piece")
    ap.add_argument("--no-ground", action="store_true", help="synthesize with --no-ground")
    ap.add_argument("--segment", type=float, default=5.0, help="FID window (s), default 5")
    ap.add_argument(
        "--mode",
        choices=MODES,
        help="synthesize with --mode (default: l2d synth's own default, the likely path)",
    )
    ap.add_argument(
        "--dev",
        action="store_true",
        help="development split: drop the held-out pieces, hold out every 3rd of the rest "
        "(train on the others); for choosing settings without looking at the test pieces",
    )
    ap.add_argument("--json", help="write the benchmark record")
    return ap.parse_args(argv)


def usable_pieces(corpus: Any) -> list:
    """The pieces with motion and music, sorted by id (every ``--test-every``-th is held out)."""
    return sorted((p for p in corpus.pieces if p.has_motion and p.has_audio), key=lambda p: p.id)


def split_pieces(corpus: Any, a: argparse.Namespace) -> tuple[list, list, list[str]]:
    """(pieces with motion and music, the held-out ones among them, the training ids)."""
    usable = usable_pieces(corpus)
    test = usable[:: a.test_every]
    pool = [p.id for p in corpus.pieces]
    if a.dev:  # the test pieces are left out entirely; dev pieces are held out of the rest
        gone = {p.id for p in test}
        usable = [p for p in usable if p.id not in gone]
        pool = [i for i in pool if i not in gone]
        test = usable[::3]
    test_ids = {p.id for p in test}
    return usable, test, [i for i in pool if i not in test_ids]


def real_clips(usable: list) -> list:
    """The real motion of each piece as a DanceClip (positions by our FK)."""
    from learn2dance.offline.evaluation.dance_metrics import DanceClip
    from learn2dance.realtime.motion.kinematics import forward_kinematics

    clips = []
    for p in usable:
        m = p.load_motion()
        pos, _ = forward_kinematics(m.skeleton, m.root_pos, m.angles)
        clips.append(DanceClip(pos, m.fps, m.skeleton, p.beats[:, 0], p.id, m.start_s))
    return clips


def generated_clip(
    p: Any, model: Path, out: Path, span: tuple[float, float], no_ground: bool, mode: str | None
):
    """``l2d synth`` of piece ``p``'s song (cached in ``out``: one ``--out`` per mode and
    grounding), read back with the independent BVH reader, over the span of the real
    motion."""
    from learn2dance.offline.evaluation.dance_metrics import DanceClip

    stem = out / f"synth_{p.id}"
    extra = (["--no-ground"] if no_ground else []) + (["--mode", mode] if mode else [])
    if not stem.with_suffix(".bvh").is_file():
        _run(["synth", str(model), str(p.audio_file), "-o", str(stem), *extra])
    pos, names, parents, offsets, fps = read_bvh_positions(stem.with_suffix(".bvh"))
    sk = _skeleton(names, parents, offsets)
    # the song is danced from start to end; the real motion (and its beats) cover the
    # labelled choreography only: score the generated motion over the same span
    t = np.arange(pos.shape[0]) / fps
    keep = (t >= span[0] - 1e-9) & (t <= span[1] + 1e-9)
    return DanceClip(pos[keep], fps, sk, p.beats[:, 0], p.id, float(t[keep][0])), pos.shape[0]


def print_report(rep: dict) -> None:
    from learn2dance.offline.evaluation.motion_eval import format_metric_table

    print(format_metric_table(rep))
    for k, v in rep["checks"].items():
        print(f"target {k}: {v}")
    print("FID_k dimensions with the largest gap (standardised by the real set):")
    for row in rep["fid_k_dimensions"][:12]:
        print(
            f"  {row['joint']:>14} {row['feature']:<9} mean gap {row['mean_gap']:+6.2f} sd "
            f"std ratio {row['std_ratio']:5.2f}  share {row['share']:.3f}"
        )


def main(argv: list[str] | None = None) -> int:
    a = parse_args(argv)
    from learn2dance.offline.corpus.format import load_corpus
    from learn2dance.offline.evaluation.dance_metrics import motion_report

    t0 = time.time()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    corpus = load_corpus(a.corpus)
    usable, test, train_ids = split_pieces(corpus, a)
    test_ids = {p.id for p in test}
    train_dir = out / "train_corpus"
    corpus.subset(train_ids)  # validates the ids
    _write_subset(Path(a.corpus), train_dir, train_ids)
    model = out / "model"
    if not (model / "model.json").is_file():
        _run(["train", str(train_dir), "-o", str(model)])
    print(f"trained ({time.time() - t0:.0f} s); held out {sorted(test_ids)}", file=sys.stderr)
    real_all = real_clips(usable)
    span = {c.piece: (c.start_s, c.start_s + (c.positions.shape[0] - 1) / c.fps) for c in real_all}
    gen = []
    for p in test:
        clip, n = generated_clip(p, model, out, span[p.id], a.no_ground, a.mode)
        gen.append(clip)
        print(f"  {p.id}: {n} frames read back ({time.time() - t0:.0f} s)", file=sys.stderr)
    real_test = [c for c in real_all if c.piece in test_ids]
    rep = motion_report(real_test, gen, segment_s=a.segment)
    rep["real_vs_real"] = motion_report(real_all, real_all[:1], segment_s=a.segment)["real_vs_real"]
    rep["checks"] = _check_targets(rep)
    rep["held_out"] = sorted(test_ids)
    rep["split"] = "dev" if a.dev else "test"
    rep["fid_k_dimensions"] = kinetic_gap(real_test, gen, a.segment)
    print_report(rep)
    print(f"total {time.time() - t0:.0f} s", file=sys.stderr)
    if a.json:
        _record(a, rep, argv)
    return 0


def kinetic_gap(real: list, gen: list, segment_s: float) -> list[dict]:
    """Per kinetic feature dimension (SMPL joint x {horizontal speed^2, vertical speed^2,
    acceleration}): the generated mean minus the real mean and the generated / real std,
    both in units of the real std (the standardisation FID_k uses), and the dimension's
    share of the sum of squared mean gaps plus squared std gaps; sorted by share."""
    from learn2dance.offline.evaluation.dance_features import SMPL_JOINTS
    from learn2dance.offline.evaluation.dance_metrics import clip_features

    rk = np.concatenate([clip_features(c, segment_s)[0] for c in real])
    gk = np.concatenate([clip_features(c, segment_s)[0] for c in gen])
    mu, sd = rk.mean(axis=0), rk.std(axis=0) + 1e-10
    gap = (gk.mean(axis=0) - mu) / sd
    ratio = gk.std(axis=0) / sd
    cost = gap**2 + (ratio - 1) ** 2
    kinds = ("h_speed2", "v_speed2", "accel")
    rows = [
        {
            "joint": SMPL_JOINTS[d // 3],
            "feature": kinds[d % 3],
            "mean_gap": float(gap[d]),
            "std_ratio": float(ratio[d]),
            "share": float(cost[d] / cost.sum()),
        }
        for d in range(rk.shape[1])
    ]
    return sorted(rows, key=lambda r: -r["share"])


def _write_subset(src: Path, dst: Path, ids: list[str]) -> None:
    """A corpus directory with only ``ids`` (corpus.json rewritten; the other files
    hard-linked where the file system allows, else copied: a corpus may not point outside
    its folder through symbolic links, see ``offline.corpus.format.confined``)."""
    import json
    import shutil

    def link(a: str, b: str) -> None:
        try:
            os.link(a, b)
        except OSError:
            shutil.copy2(a, b)

    def put(a: Path, b: Path) -> None:
        if a.is_dir():
            shutil.copytree(a, b, copy_function=link)
        else:
            link(str(a), str(b))

    if dst.exists():
        shutil.rmtree(dst)
    (dst / "pieces").mkdir(parents=True)
    meta = json.loads((src / "corpus.json").read_text(encoding="utf-8"))
    meta["pieces"] = [
        p for p in meta["pieces"] if (p if isinstance(p, str) else p.get("id")) in ids
    ]
    (dst / "corpus.json").write_text(json.dumps(meta, indent=1), encoding="utf-8")
    for name in os.listdir(src):
        if name not in ("pieces", "corpus.json") and not name.endswith(".json"):
            put(src / name, dst / name)
    for i in ids:
        put(src / "pieces" / i, dst / "pieces" / i)


def _record(a: argparse.Namespace, rep: dict, argv: list[str] | None) -> None:
    from tests.benchmarks.record import figure, write

    g, r, d, f = rep["generated"], rep["real"], rep["distribution"], rep["real_vs_real"]
    tag = (" (no grounding)" if a.no_ground else "") + (f" (--mode {a.mode})" if a.mode else "")
    figs = [
        figure(
            f"lowest foot height median, generated{tag}",
            g["lowest_foot_median_cm"],
            "cm",
        ),
        figure(f"lowest foot height p90, generated{tag}", g["lowest_foot_p90_cm"], "cm"),
        figure(f"foot skating, generated{tag}", g["foot_skating"]),
        figure("foot skating, real", r["foot_skating"]),
        figure(f"BAS (Bailando), generated{tag}", g["bas"], digits=3),
        figure("BAS (Bailando), real", r["bas"], digits=3),
        figure(
            f"kinematic beats per music beat, generated{tag}", g["kin_beats_per_beat"], digits=3
        ),
        figure(f"FID_k generated vs real{tag}", d["fid_k"], digits=3),
        figure("FID_k real vs real (floor)", f["fid_k"], digits=3),
        figure(f"FID_g generated vs real{tag}", d["fid_g"], digits=3),
        figure("FID_g real vs real (floor)", f["fid_g"], digits=3),
    ]
    title = (
        f"Held-out Waltz songs through l2d train + l2d synth{tag}, BVH read back by the bvh package"
    )
    write(a.json, "tests.benchmarks.eval_waltz_motion", title, figs, rep, argv)


if __name__ == "__main__":
    sys.exit(main())
