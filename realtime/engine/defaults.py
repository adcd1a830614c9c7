"""The engine's default stages for a model: the live beat tracker
(:func:`default_tracker`) and the pose generator of its figure models
(:func:`default_generator`)."""

from __future__ import annotations

from learn2dance.realtime.choreography.model import TRACKED_METERS, DanceModel
from learn2dance.realtime.engine.config import EngineConfig
from learn2dance.realtime.engine.protocols import Generator, Tracker
from learn2dance.realtime.errors import ModelError


def default_tracker(model: DanceModel, cfg: EngineConfig) -> Tracker:
    """The live tracker for ``model`` (``cfg.beat_activation``: ``hybrid`` = ``BeatTracker``
    with the network's downbeat evidence, ``network`` = the network + bar-pointer tracker,
    else ``BeatTracker`` with that activation): the meter estimated among the model's meters
    (multi-meter models, and a meter the tracker cannot follow, e.g. a 5/4 corpus, among
    2, 3, 4 as ``l2d synth`` does), the tempo prior of the model's training tempo."""
    from learn2dance.realtime.beats.factory import make_live_tracker

    kwargs = model.tracker_kwargs(cfg.model_tempo)
    if model.multi_meter:
        return make_live_tracker(
            int(model.sample_rate),
            meter=None,
            meters=model.tracked_meters,
            activation=cfg.beat_activation,
            **kwargs,
        )
    return make_live_tracker(
        int(model.sample_rate),
        meter=model.meter if model.meter in TRACKED_METERS else None,
        activation=cfg.beat_activation,
        **kwargs,
    )


def default_generator(model: DanceModel, cfg: EngineConfig) -> Generator:
    """The pose generator of the model's figure models (:class:`FigureStream`), grounded
    (:class:`~.motion.grounding.GroundedStream`) unless ``cfg.ground`` is off."""
    if model.figure_models is None:
        raise ModelError(model.source, "model has no figure models: cannot make poses")
    from learn2dance.realtime.motion.figure_models import DEFAULT_DEVIATION_SMOOTH
    from learn2dance.realtime.motion.pose_stream import FigureStream

    stream = FigureStream(
        model.figure_models,
        seed=cfg.seed,
        fps=cfg.fps,
        accent=cfg.beat_accent,
        meter=model.meter,
        smooth=DEFAULT_DEVIATION_SMOOTH,
    )
    from learn2dance.realtime.motion.grounding import (
        GroundedStream,
        can_ground,
        generated_settings,
    )

    if not cfg.ground or not can_ground(model.figure_models.skeleton):
        return stream  # off, or a skeleton without two legs to stand on
    return GroundedStream(stream, model.figure_models.skeleton, cfg.fps, generated_settings())
