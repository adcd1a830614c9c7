"""The engine's control commands (``Engine.submit(cmd, *args)``; OSC ``/l2d/<cmd>``),
applied on the engine thread at the start of a block (:func:`apply_control`).

Commands: ``mode`` (best | likely | exchangeable), ``lag`` (bars), ``seed``, ``figure``
(force the next bar's figure), ``meter`` (beats per bar), ``accent`` (beat accent of the
motion), ``tempo`` (a BPM hint for the tracker), ``pause``, ``resume``, ``stop``,
``skeleton`` (OSC outputs resend ``/l2d/skeleton``). A bad
argument raises :class:`ParameterError` (or ValueError / TypeError / IndexError from
the conversions); the engine counts it as rejected.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.figure_models import check_beat_accent

SEED_MAX = 2**32 - 1  #: the largest seed (numpy's SeedSequence takes 32-bit seeds)


def apply_control(engine: Any, cmd: str, args: tuple) -> None:
    """Apply control command ``cmd`` with ``args`` to ``engine`` (an :class:`Engine`)."""
    handler = _HANDLERS.get(cmd)
    if handler is None:
        raise ParameterError(f"unknown command {cmd!r}")
    handler(engine, args)


def _mode(engine: Any, args: tuple) -> None:
    engine.decoder.set_mode(str(args[0]))


def _lag(engine: Any, args: tuple) -> None:
    engine.decoder.set_lag(args[0])  # 0..MAX_LAG_BARS, taken at a bar the lattice allows


def _seed(engine: Any, args: tuple) -> None:
    seed = int(args[0])
    if not 0 <= seed <= SEED_MAX:
        raise ParameterError(f"seed must be 0..{SEED_MAX}, got {seed}")
    engine.decoder.set_seed(seed)


def _figure(engine: Any, args: tuple) -> None:
    lab = str(args[0])
    index = engine.decisions.label_index
    if lab not in index:
        raise ParameterError(f"unknown figure {lab!r}")
    engine.decisions.forced = index[lab]


def _meter(engine: Any, args: tuple) -> None:
    m = int(args[0])
    engine.tracker.set_meter(m)
    if hasattr(engine.gen, "meter"):
        engine.gen.meter = m  # the beat accent's beats per bar, from the next bar on
    model = engine.model
    if m not in (model.tracked_meters or (model.meter,)):
        trained = ", ".join(str(x) for x in (model.meters or (model.meter,)))
        engine.st.log(f"meter set to {m}; the model was trained in {trained}")


def _accent(engine: Any, args: tuple) -> None:
    a = check_beat_accent(args[0])
    if not hasattr(engine.gen, "accent"):
        raise ParameterError("this pose generator has no beat accent")
    engine.gen.accent = a  # FigureStream applies it from the next bar on


def _tempo(engine: Any, args: tuple) -> None:
    bpm = float(args[0])
    if not (math.isfinite(bpm) and 20 <= bpm <= 400):
        raise ParameterError(f"tempo hint must be 20..400 BPM, got {bpm}")
    engine.tracker.tempo_hint(bpm)


def _pause(engine: Any, args: tuple) -> None:
    engine.paused = True


def _resume(engine: Any, args: tuple) -> None:
    engine.paused = False


def _stop(engine: Any, args: tuple) -> None:
    engine.stopped = True


def _skeleton(engine: Any, args: tuple) -> None:
    """``/l2d/skeleton/get``: every OSC output sends ``/l2d/skeleton`` now (and to the
    asker, ``args[0]`` = its (host, port), when given)."""
    extra = [tuple(args[0])] if args and args[0] else []
    for s in engine.sinks:
        send = getattr(s, "send_skeleton", None)
        if send is not None:
            send(extra=extra)


_HANDLERS: dict[str, Callable[[Any, tuple], None]] = {
    "mode": _mode,
    "lag": _lag,
    "seed": _seed,
    "figure": _figure,
    "meter": _meter,
    "accent": _accent,
    "tempo": _tempo,
    "pause": _pause,
    "resume": _resume,
    "stop": _stop,
    "skeleton": _skeleton,
}
