"""The live tracker for an activation name: ``"hybrid"`` is the classic tracker's beats
with the beat network's downbeat evidence in its bar filter
(:class:`~learn2dance.realtime.beats.tracker.BeatTracker` with ``downbeats="network"``);
``"network"`` is the network + bar-pointer tracker
(:class:`~learn2dance.realtime.beats.neural.NeuralBeatTracker`); ``"learned"``,
``"flux"`` or a weights ``.npz`` are the classic tracker with that beat activation and
its hand-weighted bar accents only."""

from __future__ import annotations

from pathlib import Path

NETWORK = "network"
HYBRID = "hybrid"
#: what the live engine and ``l2d beats --online`` run by default (chosen on the dev sets:
#: the classic tracker's beats, higher downbeat F and meter accuracy, docs/beats.md)
DEFAULT_ACTIVATION = HYBRID
#: the online-only names (the offline mode takes learned, flux or a weights .npz)
ONLINE_ONLY = (NETWORK, HYBRID)
#: the hybrid's settings (chosen on the dev sets, ``tests/benchmarks/eval_beats_field.py``)
HYBRID_SETTINGS = {
    "downbeats": "network",
    "downbeat_weight": 0.75,
    "accent_weight": 1.0,
    "bar_realign": 0.002,
    "bar_realign_irregular": 0.3,
    "bar_wait_s": 0.01,
}


def make_live_tracker(sample_rate: int, activation: str | Path | None = None, **kwargs):
    """A causal tracker (``process`` / ``reset`` / ``set_meter`` / ``tempo_hint`` /
    ``predict``); ``kwargs``: meter, meters, channels, tempo prior, bpm range."""
    act = DEFAULT_ACTIVATION if activation is None else activation
    if str(act) == NETWORK:
        from learn2dance.realtime.beats.neural import NeuralBeatTracker

        return NeuralBeatTracker(sample_rate, **kwargs)
    from learn2dance.realtime.beats.tracker import BeatTracker

    if str(act) == HYBRID:
        return BeatTracker(sample_rate, activation="learned", **HYBRID_SETTINGS, **kwargs)
    return BeatTracker(sample_rate, activation=act, **kwargs)
