"""Replay with look-ahead (``--lookahead``, file sources only): the whole file analysed
before playback exactly as ``l2d synth`` does (:func:`analyse_file` -> :class:`FileAnalysis`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learn2dance.realtime.beats.tracker import downbeats_to_bars
from learn2dance.realtime.choreography.model import TRACKED_METERS, DanceModel
from learn2dance.realtime.engine.streaming_features import bar_descriptor
from learn2dance.realtime.errors import L2DError


@dataclass
class FileAnalysis:
    """Whole-file analysis for look-ahead replay (what ``l2d synth`` computes).

    bars : (T+1,) bar boundaries (s); beats (B,), positions (B,); log_b (T, S) over the
    decoding states; descriptors (T, D)"""

    bars: np.ndarray
    beats: np.ndarray
    positions: np.ndarray
    log_b: np.ndarray
    descriptors: np.ndarray
    tempo_bpm: float
    meter: int = 0  #: the meter tracked (the model's, or estimated among its meters)


def analyse_file(
    y: np.ndarray, sr: int, model: DanceModel, *, model_tempo: bool = True
) -> FileAnalysis:
    """Track beats and bars offline, cut the whole-file CSCC into bars, score every bar:
    the analysis ``l2d synth`` does (``track_offline`` with the model meter, downbeats to
    boundaries, bars ending after the audio dropped, ``cscc`` + ``bar_features``), so both
    see the same bars and the same emission scores."""
    from learn2dance.realtime.beats.offline import track_offline
    from learn2dance.realtime.choreography.cscc import bar_features, cscc, frame_times

    duration = y.shape[0] / sr
    if model.multi_meter:  # estimated among the model's meters, as l2d synth does
        ob = track_offline(
            y, sr, meter=None, meters=model.tracked_meters, **model.tracker_kwargs(model_tempo)
        )
    else:
        meter = model.meter if model.meter in TRACKED_METERS else None
        ob = track_offline(y, sr, meter=meter, **model.tracker_kwargs(model_tempo))
    bars = downbeats_to_bars(np.asarray(ob.downbeats, float), duration)
    bars = bars[bars <= duration + 0.05]
    if bars.size < 2:
        raise L2DError(f"{model.source}: no complete bar found in the audio")
    F = cscc(y, sr, model.features)
    times = frame_times(F.shape[0], model.features)
    segs = bar_features(F, times, bars)
    states = model.decoding_states()
    log_b = np.asarray(states.score_bars(segs))
    pen = states.meter_penalty(ob.meter)
    if pen is not None:
        log_b = log_b + pen[None, :]
    desc = np.stack([bar_descriptor(s) for s in segs])
    return FileAnalysis(
        bars,
        np.asarray(ob.beats),
        np.asarray(ob.positions),
        log_b,
        desc,
        float(ob.tempo_bpm),
        int(ob.meter),
    )
