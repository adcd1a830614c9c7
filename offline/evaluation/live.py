"""End-to-end live evaluation (``l2d eval TEST_CORPUS --model MODEL --live``).

The real live engine (:class:`~learn2dance.realtime.engine.engine.Engine`: the beat
tracker, the streaming bar features, the commit rule of the online decoder, the pose
generator) runs on each test piece's audio, replayed at full speed, and the figure stream
it *emits* (the ``on_bar`` announcements every output receives: start time and bar unit
of every bar, hold bars included) is scored against the piece's labelled bars the
paper's way:

- each emitted bar is matched to the labelled bar it overlaps most in time; when several
  emitted bars pick the same labelled bar, the one with the largest overlap is its match
  and the others are *extra*. Emitted bars before the first labelled bar or after the
  last one are not scored (the labels say nothing there: a ballroom piece's labels cover
  about a minute of a song of up to four); they are counted as ``outside_bars``. A bar
  with less than a tenth of its length inside the labelled span counts as outside (it
  ends a few ms after the first labelled bar starts: an error of its end, not a bar);
- a matched labelled bar gets the assessment level of the emitted bar unit against its
  own (L0 exact, L1 in the model's exchangeable group, L2 danced in the same piece, L3
  no match: :func:`~.choreography.assessment_levels`); a labelled bar no emitted bar
  matches is *missed*; missed and extra bars count at L3;
- APS = mean penalty over the labelled bars plus the extra bars; ``levels`` the fractions
  of L0..L3 over the same set; ``bar_start_error_ms``: the median and 90th percentile of
  ``|emitted start - labelled start|`` over the matched bars.

With ``delay_bars = L`` the engine runs in broadcast mode (``l2d live --delay-bars L``):
each figure is committed having heard its bar and ``L - 1`` more, and the emitted stream
is the delayed one, stamped in the time of the (delayed) audio, as receivers get it.

The engine decodes the single best path here (``mode="best"``, not the show's default
likely path): its APS is the online counterpart of the offline single best path, the
paper's reference scenario, so the two are compared like for like.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from learn2dance.offline.corpus.format import Corpus, Piece
from learn2dance.offline.evaluation.choreography import assessment_levels
from learn2dance.offline.training.exchangeable import group_lists
from learn2dance.realtime.audio.sources import ArraySource
from learn2dance.realtime.engine.engine import Engine, EngineConfig
from learn2dance.realtime.engine.sinks import BarInfo, Sink

Progress = Callable[[str], None]


@dataclass(frozen=True)
class EmittedBar:
    """One bar of the emitted figure stream: ``[start, end)`` s of audio, its bar unit."""

    start: float
    end: float
    label: str
    hold: bool = False


class BarCollector(Sink):
    """A sink that keeps every ``on_bar`` announcement (what OSC / VMC receivers get)."""

    name = "eval_bars"

    def __init__(self) -> None:
        self.infos: list[BarInfo] = []

    def on_bar(self, bar: BarInfo) -> None:
        self.infos.append(bar)

    def emitted(self, end_s: float) -> list[EmittedBar]:
        """The announced bars; a bar ends where the next one starts (the last at its
        planned end, at most ``end_s``)."""
        out = []
        for i, b in enumerate(self.infos):
            nxt = self.infos[i + 1].t if i + 1 < len(self.infos) else min(end_s, b.t + b.duration_s)
            if nxt > b.t:
                out.append(EmittedBar(float(b.t), float(nxt), b.label, bool(b.extra.get("hold"))))
        return out

    def stats(self) -> dict:
        return {"bars": len(self.infos)}


class StillPose:
    """Pose generator for a model without figure models: the figures committed do not
    depend on the poses, so the figure stream is the same as with them."""

    def __init__(self, n_joints: int = 1) -> None:
        self._pose = type("Pose", (), {"root_pos": np.zeros(3), "angles": np.zeros((n_joints, 3))})

    def begin_bar(self, label: str, *, duration_s: float, meter: int | None = None) -> None:
        pass

    def set_duration(self, duration_s: float) -> None:
        pass

    def pose(self, phase: float) -> Any:
        return self._pose


def match_bars(
    emitted: list[EmittedBar], bar_times: np.ndarray
) -> tuple[dict[int, int], list[int]]:
    """Match emitted bars to labelled bars (``bar_times`` (T+1,) boundaries). Returns
    ``(matches {labelled bar: emitted bar}, extra emitted bars)`` (module docstring)."""
    bt = np.asarray(bar_times, float)
    if not emitted or bt.size < 2:
        return {}, list(range(len(emitted)))
    # (bars outside the labelled span are left out by the caller, :func:`inside_span`)
    s = np.array([e.start for e in emitted])[:, None]
    e = np.array([e.end for e in emitted])[:, None]
    ov = np.minimum(e, bt[None, 1:]) - np.maximum(s, bt[None, :-1])  # (E, T)
    ov = np.maximum(ov, 0.0)
    best = np.argmax(ov, axis=1)
    best_ov = ov[np.arange(len(emitted)), best]
    matches: dict[int, int] = {}
    extra: list[int] = []
    for i in np.argsort(-best_ov, kind="stable"):
        t = int(best[i])
        if best_ov[i] <= 0 or t in matches:
            extra.append(int(i))
        else:
            matches[t] = int(i)
    return matches, sorted(extra)


#: an emitted bar with less than this fraction of its length inside the labelled span is
#: outside it (a bar that ends a few ms after the first labelled bar starts is a bar-start
#: error at the span's edge, not an extra bar)
EDGE_FRACTION = 0.1


def inside_span(
    emitted: list[EmittedBar], bar_times: np.ndarray, min_inside: float = EDGE_FRACTION
) -> list[EmittedBar]:
    """The emitted bars with at least ``min_inside`` of their length inside the labelled
    span ``[bar_times[0], bar_times[-1])`` (0: any overlap)."""
    a, b = float(bar_times[0]), float(bar_times[-1])
    out = []
    for e in emitted:
        inside = min(e.end, b) - max(e.start, a)
        if inside > 0 and inside >= min_inside * (e.end - e.start):
            out.append(e)
    return out


def live_levels(
    emitted: list[EmittedBar],
    piece: Piece,
    groups: dict[str, set[str]],
    min_inside: float = EDGE_FRACTION,
) -> dict[str, Any]:
    """The levels of one piece's emitted stream: ``levels`` (T + extra,) ints (labelled
    bars in order, then one L3 per extra bar), ``start_errors_s`` of the matched bars,
    ``missed``, ``extra`` and ``outside`` counts."""
    ref = piece.bar_unit_labels()
    n_all = len(emitted)
    emitted = inside_span(emitted, piece.bar_times, min_inside)
    matches, extra = match_bars(emitted, piece.bar_times)
    song = set(ref)
    lv = np.full(len(ref) + len(extra), 3, dtype=int)
    idx = sorted(matches)
    if idx:
        pred = [emitted[matches[t]].label for t in idx]
        lv[idx] = assessment_levels(pred, [ref[t] for t in idx], groups, song)
    err = np.array([abs(emitted[matches[t]].start - piece.bar_times[t]) for t in idx])
    return {
        "levels": lv,
        "start_errors_s": err,
        "missed": len(ref) - len(matches),
        "extra": len(extra),
        "outside": n_all - len(emitted),
        "hold": sum(1 for e in emitted if e.hold),
    }


def run_live(
    model: Any,
    samples: np.ndarray,
    *,
    delay_bars: int = 0,
    seed: int = 0,
    block_size: int = 512,
    mode: str = "best",
) -> tuple[list[EmittedBar], dict[str, Any]]:
    """Run the live engine on ``samples`` (mono, at the model's rate) as fast as it goes,
    decoding the ``mode`` path; returns the emitted bars and the engine's stats."""
    sink = BarCollector()
    gen = StillPose() if model.figure_models is None else None
    cfg = EngineConfig(mode=mode, seed=seed, delay_bars=delay_bars)
    eng = Engine(model, [sink], cfg, generator=gen, block_size=block_size)
    sr = int(model.sample_rate)
    st = eng.run(ArraySource(samples, sr, block_size=block_size, speed=0))
    return sink.emitted(samples.shape[0] / sr), st


def _percentiles_ms(err_s: np.ndarray) -> dict[str, float | None]:
    if err_s.size == 0:
        return {"median": None, "p90": None}
    return {
        "median": round(float(np.median(err_s)) * 1e3, 2),
        "p90": round(float(np.percentile(err_s, 90)) * 1e3, 2),
    }


def summarise_live(rows: list[dict[str, Any]], delay_bars: int) -> dict[str, Any]:
    """The ``live`` object from per-piece results (:func:`live_levels` plus ``piece``,
    ``audio_s``, ``wall_s``, ``delay_s``); also pools the pieces of several folds."""
    lv = np.concatenate([r["levels"] for r in rows]) if rows else np.zeros(0, int)
    err = np.concatenate([r["start_errors_s"] for r in rows]) if rows else np.zeros(0)
    audio = sum(r["audio_s"] for r in rows)
    counts = np.bincount(lv, minlength=4)[:4]
    return {
        "aps": float(lv.mean()) if lv.size else None,
        "levels": [float(c / lv.size) for c in counts] if lv.size else [None] * 4,
        "level_counts": [int(c) for c in counts],
        "n_bars": int(sum(len(r["levels"]) - r["extra"] for r in rows)),
        "bar_start_error_ms": _percentiles_ms(err),
        "missed_bars": int(sum(r["missed"] for r in rows)),
        "extra_bars": int(sum(r["extra"] for r in rows)),
        "outside_bars": int(sum(r.get("outside", 0) for r in rows)),
        "hold_bars": int(sum(r["hold"] for r in rows)),
        "delay_bars": int(delay_bars),
        "delay_s": [r["delay_s"] for r in rows],
        "realtime_factor": sum(r["wall_s"] for r in rows) / audio if audio > 0 else None,
        "per_piece": [
            {
                "piece": r["piece"],
                "aps": round(float(np.mean(r["levels"])), 4) if len(r["levels"]) else None,
                "missed": r["missed"],
                "extra": r["extra"],
                "hold": r["hold"],
            }
            for r in rows
        ],
    }


def live_rows(
    model: Any,
    pieces: list[Piece],
    *,
    delay_bars: int = 0,
    seed: int = 0,
    progress: Progress | None = None,
) -> list[dict[str, Any]]:
    """Run the engine on every piece with audio and score it (:func:`live_levels`)."""
    groups = {u: set(v) for u, v in group_lists(model.groups, model.labels).items()}
    rows = []
    for p in pieces:
        if not p.has_audio:
            continue
        y, _ = p.load_audio(sr=int(model.sample_rate))
        t0 = time.perf_counter()
        emitted, st = run_live(model, y, delay_bars=delay_bars, seed=seed)
        r = live_levels(emitted, p, groups)
        r.update(
            emitted=[(round(e.start, 4), round(e.end, 4), e.label, e.hold) for e in emitted],
            piece=p.id,
            audio_s=y.shape[0] / model.sample_rate,
            wall_s=time.perf_counter() - t0,
            delay_s=st.get("broadcast", {}).get("delay_s", 0.0),
        )
        rows.append(r)
        if progress:
            aps = float(np.mean(r["levels"])) if len(r["levels"]) else float("nan")
            progress(
                f"live (delay {delay_bars} bars) {p.id}: APS {aps:.3f}, "
                f"missed {r['missed']}, extra {r['extra']}"
            )
    return rows


def evaluate_live(
    model: Any,
    corpus: Corpus,
    *,
    delay_bars: int = 0,
    seed: int = 0,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """The ``live`` object of ``l2d eval --live`` for ``model`` on ``corpus``'s pieces."""
    rows = live_rows(model, corpus.pieces, delay_bars=delay_bars, seed=seed, progress=progress)
    return summarise_live(rows, delay_bars)


def format_live(live: dict[str, Any], offline_aps: float | None = None) -> str:
    """Text lines for the ``live`` object (beside offline single best, if given)."""
    e = live["bar_start_error_ms"]
    lv = "  ".join(f"{100 * f:4.1f}%" if f is not None else "  n/a" for f in live["levels"])
    aps = "n/a" if live["aps"] is None else f"{live['aps']:.3f}"
    gap = ""
    if live["aps"] is not None and offline_aps is not None:
        gap = f" (offline single best {offline_aps:.3f}, gap {live['aps'] - offline_aps:+.3f})"
    med = "n/a" if e["median"] is None else f"{e['median']:.0f}"
    p90 = "n/a" if e["p90"] is None else f"{e['p90']:.0f}"
    return (
        f"{'Live engine, delay ' + str(live['delay_bars']) + ' bars':<28} {aps:>6}   {lv}{gap}\n"
        f"live: {live['n_bars']} labelled bars, missed {live['missed_bars']}, extra "
        f"{live['extra_bars']}, hold {live['hold_bars']} (outside the labelled bars, not "
        f"scored: {live['outside_bars']}); bar-start error median {med} ms, "
        f"p90 {p90} ms"
    )
