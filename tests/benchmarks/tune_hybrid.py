"""Choose the hybrid tracker's evidence weights on the dev sets (never test).

The hybrid (``BeatTracker(downbeats="network")``) emits the classic tracker's beats; only
its bar filter differs. So the classic tracker runs once per dev file (meter estimated and
meter given), each beat's accent evidence is recorded, the network's
``log(p(downbeat) / p(beat))`` at the beats is computed as the hybrid computes it
(``downbeat_net.NetworkDownbeats``), and the bar filter is replayed with each
(``downbeat_weight``, ``accent_weight``) of the grid. Printed per setting: downbeat F and
meter accuracy per dev set (rendered dev, ballroom dev, synthetic), the numbers
``eval_beats_field.py`` computes (the replay can differ from a full run in the meter
reported after the last beat). A grid entry ``W:A`` replays with the hybrid's bar
re-alignment settings (``factory.HYBRID_SETTINGS``), ``W:A:R:RI`` with ``bar_realign`` R and
``bar_realign_irregular`` RI (an irregular interval as the tracker decides it, from the
beat times).

Usage::

    python -m tests.benchmarks.tune_hybrid --rendered SET [--weights NPZ ...] [--grid 0.5:1 1:1 0.75:1:0.02:0.02]
        [--ballroom-train] [--own-evidence]

With several ``--weights`` the classic tracker is recorded once and the grid is replayed
with each network's evidence (one table per weights file).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from learn2dance.realtime.beats import tracker as T  # noqa: E402
from tests.benchmarks import eval_beats_field as E  # noqa: E402

#: the bar filter's hysteresis (``_BarFilter.hold_ratio``)
HOLD_RATIO = 3.0
GRID = [(0.0, 1.0)] + [(w, a) for a in (1.0, 0.5, 0.0) for w in (0.5, 0.75, 1.0, 1.5, 2.0, 3.0)]


def _grid_entry(text: str) -> tuple[float, float, float, float]:
    """``W:A`` or ``W:A:R:RI`` as (downbeat_weight, accent_weight, bar_realign,
    bar_realign_irregular)."""
    from learn2dance.realtime.beats.factory import HYBRID_SETTINGS

    v = [float(x) for x in text.split(":")]
    if len(v) == 2:
        v += [HYBRID_SETTINGS["bar_realign"], HYBRID_SETTINGS["bar_realign_irregular"]]
    if len(v) == 4:
        v.append(HOLD_RATIO)
    if len(v) != 5:
        raise SystemExit(f"tune_hybrid: a grid entry is W:A, W:A:R:RI or W:A:R:RI:H, got {text!r}")
    return v[0], v[1], v[2], v[3], v[4]


def irregular(beats: np.ndarray) -> list[bool]:
    """Per beat after the first: was its interval irregular (the tracker's rule: outside
    [1 / r, r] x the interval before it)?"""
    ibi = np.diff(beats)
    return [T.irregular_interval(ibi[k - 1] if k else 0.0, ibi[k]) for k in range(ibi.size)]


class _Recorder(T.BeatTracker):
    """The classic tracker, recording each beat's accent evidence instead of using it."""

    def _bar_update(self, t: int) -> None:
        ev = self._accent_evidence(t)
        if ev is not None:
            bf, down, prev = ev
            self.log.append((self._fe.frame_time(bf), down, prev, t))


def record(it, given: bool, wait: int | None = None) -> dict:
    """The classic tracker's beats and each beat's accent evidence (``wait``: read
    ``wait`` frames after the beat instead of the classic tracker's 3)."""
    bt = _Recorder(it.sr, meter=it.meter if given else None)
    bt.log = []
    if wait is not None:
        bt._bar_delay = wait
    b, _, _ = E.run_causal(bt, E._mono(it.y))
    return {"beats": b, "log": bt.log}


def net_evidence(y: np.ndarray, sr: int, log: list, weights, cut: bool = False) -> np.ndarray:
    """The hybrid's network evidence at the log's beat times (its front end and network,
    all frames kept; ``cut``: only the network frames completed by the classic frame at
    which the log entry was read)."""
    from learn2dance.realtime.beats.downbeat_net import NetworkDownbeats
    from learn2dance.realtime.beats.frontend import OnsetFrontend
    from learn2dance.realtime.beats.neural import mono_samples

    fe = OnsetFrontend(sr)
    dn = NetworkDownbeats(fe, weights, history=y.shape[0] // fe.hop + 8)
    fe.push(mono_samples(y), dn.on_frame)
    total = dn.frames
    out = []
    for x in log:
        # network frame j completes with classic frame 2 j + 1
        dn.frames = min(total, (x[3] - 1) // 2 + 1) if cut else total
        out.append(dn.evidence(x[0]))
    dn.frames = total
    return np.array(out)


def replay(it, rec: dict, net: np.ndarray, setting: tuple, given: bool, own: bool = False):
    """(downbeat F or None, meter right, 3 vs 4 right) of the bar filter on the record
    (``setting``: a :func:`_grid_entry`). ``own``: each beat's position is reported after
    its own evidence (what waiting for it would give) instead of before."""
    w, a, eps, eps_irr, hold = setting
    bar = T._BarFilter(
        (it.meter,) if given else T._METERS, eps=eps, eps_irregular=eps_irr, hold_ratio=hold
    )
    b = np.asarray(rec["beats"])
    irr = irregular(b)
    log = rec["log"]
    pos = []
    for k in range(len(b)):
        if not own and 0 < k <= len(log):
            _, down, prev, _ = log[k - 1]
            bar.update(a * down + w * net[k - 1], a * prev)
            bar.position(same_beat=True)
        if k > 0:
            bar.advance(irr[k - 1])
        if own and k < len(log):
            bar.update(a * log[k][1] + w * net[k], a * log[k][2])
        pos.append(bar.position()[1])
    d = b[np.asarray(pos, int) == 1] if b.size else b
    sc = E.field_scores(it.ref, b, it.ref_db, d)
    return (
        sc["downbeat_F"],
        float(bar.meter == it.meter),
        float((bar.meter == 3) == (it.meter == 3)),
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--rendered", type=Path, required=True, help="the set builder's folder")
    ap.add_argument(
        "--weights", nargs="+", default=[None], help="network .npz files (default the shipped one)"
    )
    ap.add_argument(
        "--grid", nargs="*", default=None, help="W:A or W:A:R:RI entries (default a grid)"
    )
    ap.add_argument(
        "--ballroom-train",
        action="store_true",
        help="also the ballroom training pieces with a bar reference (the network was "
        "trained on them, so its evidence there is optimistic)",
    )
    ap.add_argument(
        "--own-evidence",
        action="store_true",
        help="report each beat's bar position after its own evidence (the live tracker "
        "reports it before: the evidence needs audio past the latency budget)",
    )
    ap.add_argument(
        "--wait",
        type=int,
        default=None,
        help="report each beat's bar position after the evidence that has arrived this "
        "many frames (10 ms) after it (accents and network frames completed by then)",
    )
    args = ap.parse_args(argv)
    grid = [_grid_entry(g) for g in args.grid or [f"{w}:{a}" for w, a in GRID]]
    sets = {
        "rendered dev": E.ds_rendered(["dev"], args.rendered),
        "ballroom dev": E.ds_ballroom(["dev"]),
        "synth dev": E.ds_synth(["dev"]),
    }
    if args.ballroom_train:
        sets["ballroom train"] = [it for it in E.ds_ballroom(["train"]) if it.ref_db is not None]
    runs = []  # (set, item, given, record, network evidence)
    for name, items in sets.items():
        for it in items:
            for given in (False, True):
                rec = record(it, given, args.wait)
                y = E._mono(it.y)
                cut = args.wait is not None
                nets = [net_evidence(y, it.sr, rec["log"], w, cut) for w in args.weights]
                runs.append((name, it, given, rec, nets))
            print(f"{name} {it.name}", file=sys.stderr, flush=True)
    for k, weights in enumerate(args.weights):
        print(f"\nweights: {weights or 'shipped'}")
        print_grid(sets, runs, grid, k, args.own_evidence or args.wait is not None)
    return 0


def print_grid(sets: dict, runs: list, grid: list, k: int, own: bool = False) -> None:
    """The table of the grid replayed with the ``k``-th network's evidence (``own``: see
    :func:`replay`)."""
    print(
        "| downbeat_weight | accent_weight | bar_realign (irregular) hold | set | downbeat F "
        "| downbeat F, meter given | meter right | 3 vs 4 right |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for setting in grid:
        w, a, eps, eps_irr, hold = setting
        for name in sets:
            res = {
                g: [
                    replay(it, rec, nets[k], setting, g, own)
                    for s, it, g, rec, nets in runs
                    if s == name and g == gv
                ]
                for g, gv in ((0, False), (1, True))
            }
            df = [np.mean([x[0] for x in res[g] if x[0] is not None] or [np.nan]) for g in (0, 1)]
            n = sum(x[0] is not None for x in res[0])
            mr = np.mean([x[1] for x in res[0]])
            m34 = np.mean([x[2] for x in res[0]])
            print(
                f"| {w} | {a} | {eps} ({eps_irr}) {hold:g} | {name} ({n}) | {df[0]:.3f} | {df[1]:.3f} "
                f"| {mr:.3f} | {m34:.3f} |",
                flush=True,
            )


if __name__ == "__main__":
    sys.exit(main())
