"""``l2d live --clock audio|link|midi[:PORT]|auto`` and ``--link-publish``: the bar clock
of a show (``docs/clocks.md``)."""

from __future__ import annotations

import argparse
from typing import Any

from learn2dance.realtime.errors import ParameterError

CLOCKS = ("audio", "link", "midi", "auto")


def clock_type(s: str) -> str:
    """argparse ``type`` of ``--clock``: audio, link, auto, midi or midi:PORT."""
    kind = s.split(":", 1)[0]
    if kind not in CLOCKS or (":" in s and kind != "midi"):
        raise argparse.ArgumentTypeError(f"must be audio, link, midi, midi:PORT or auto, got {s!r}")
    return s


def add_clock_options(p: argparse.ArgumentParser) -> None:
    """``--clock`` and ``--link-publish``."""
    p.add_argument(
        "--clock",
        type=clock_type,
        default="audio",
        metavar="audio|link|midi[:PORT]|auto",
        help="the bar clock: the audio beat tracker; Ableton Link (tempo and bar phase "
        "from the session, quantum = the model's meter, while it has peers); MIDI clock "
        "from an input port (24 ppqn, Start/Stop/Continue, Song Position); auto = Link "
        "while a session with peers exists. Link and MIDI fall back to the audio tracker "
        "when they stop, and take over again (default: audio)",
    )
    p.add_argument(
        "--link-publish",
        action="store_true",
        help="join the Link session and publish the tracked tempo while the audio leads "
        "(with --clock audio, link or auto)",
    )


def check_clock_args(args: argparse.Namespace) -> None:
    """An external clock needs real-time input: a sound card or a file at --speed 1."""
    if args.clock == "audio" and not args.link_publish:
        return
    if args.lookahead:
        raise ParameterError(f"--clock {args.clock}: not with --lookahead (a replay analysis)")
    if args.speed != 1:
        raise ParameterError(
            f"--clock {args.clock} / --link-publish: needs real-time input (a sound card, or "
            f"a file at --speed 1), got --speed {args.speed:g}"
        )


def open_clock(args: argparse.Namespace, model: Any) -> Any:
    """The external clock of ``--clock`` (None for the audio tracker alone)."""
    kind, _, port = str(args.clock).partition(":")
    meter = max(1, int(model.meter))
    if kind in ("link", "auto") or args.link_publish:
        from learn2dance.realtime.clock.link import LinkClock

        return LinkClock(meter, publish=args.link_publish, lead=kind in ("link", "auto"))
    if kind == "midi":
        from learn2dance.realtime.clock.midi import MidiClock

        return MidiClock(port or None)
    return None


def clock_text(args: argparse.Namespace, clock: Any, model: Any) -> str:
    """The start-up log line of the clock."""
    if clock is None:
        return "audio (the beat tracker; bars from the tracked downbeats)"
    if clock.name == "midi":
        return f"MIDI clock from {clock.port_name!r} while it runs, else the audio beat tracker"
    lead = (
        "while the session has peers, else the audio beat tracker"
        if clock.lead
        else ("the audio beat tracker (publishing its tempo to the session)")
    )
    return f"Ableton Link (quantum {model.meter}) {lead}"
