"""The live tracker for an activation name: ``"network"`` is the network + bar-pointer
tracker (:class:`~learn2dance.realtime.beats.neural.NeuralBeatTracker`); ``"learned"``,
``"flux"`` or a weights ``.npz`` are the classic tracker
(:class:`~learn2dance.realtime.beats.tracker.BeatTracker`) with that beat activation."""

from __future__ import annotations

from pathlib import Path

#: what the live engine and ``l2d beats --online`` run by default
DEFAULT_ACTIVATION = "learned"
NETWORK = "network"


def make_live_tracker(sample_rate: int, activation: str | Path | None = None, **kwargs):
    """A causal tracker (``process`` / ``reset`` / ``set_meter`` / ``tempo_hint`` /
    ``predict``); ``kwargs``: meter, meters, channels, tempo prior, bpm range."""
    act = DEFAULT_ACTIVATION if activation is None else activation
    if str(act) == NETWORK:
        from learn2dance.realtime.beats.neural import NeuralBeatTracker

        return NeuralBeatTracker(sample_rate, **kwargs)
    from learn2dance.realtime.beats.tracker import BeatTracker

    return BeatTracker(sample_rate, activation=act, **kwargs)
