"""The ``/l2d`` control namespace: each address, its argument and the range it accepts.

Pure functions, no sockets. :func:`validate` turns one OSC message (address, arguments)
into the engine command it asks for, or says why not; the server (:mod:`.server`) counts
the answer. As artists' tools send them (TouchOSC faders and TouchDesigner CHOPs send
floats; buttons send 1.0 on press and 0.0 on release):

- an int argument accepts a whole-number float (``/l2d/lag 2.0``); a float accepts an int;
- a trigger (``/l2d/pause``, ``/l2d/resume``, ``/l2d/stop``, ``/l2d/skeleton/get``) takes
  no argument or one number (or an OSC bool): it acts on >= 0.5; a value < 0.5 (the
  button's release) is *ignored*, not rejected;
- every value is range-checked against :data:`LIMITS` (``l2d live --help`` and
  docs/control.md list them);
- ``/l2d/status`` is answered by the server itself (no engine command): no argument or
  a trigger value replies to the sender's address, a number 1024..65535 to that port on
  the sender's host (TouchOSC and TouchDesigner send from another port than they listen on).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from learn2dance.realtime.choreography.online_decoder import MAX_LAG_BARS, normalise_mode
from learn2dance.realtime.errors import ParameterError

MAX_SEED = 2**32 - 1  #: /l2d/seed upper bound
MAX_LABEL_CHARS = 64  #: /l2d/figure: the longest figure label accepted
TEMPO_RANGE_BPM = (20.0, 400.0)
METERS = (2, 3, 4)


@dataclass(frozen=True)
class Arg:
    """One address's argument: ``kind`` is ``int`` | ``float`` | ``str`` | ``trigger`` |
    ``status``; ``lo``..``hi`` the accepted range (``hi_open``: ``hi`` itself excluded)."""

    kind: str
    lo: float = -math.inf
    hi: float = math.inf
    hi_open: bool = False
    text: str = ""  #: the range as the docs say it


#: address -> (engine command, argument)
NAMESPACE: dict[str, tuple[str, Arg]] = {
    "/l2d/mode": ("mode", Arg("str", text="best | likely | exchangeable")),
    "/l2d/lag": ("lag", Arg("int", 0, MAX_LAG_BARS, text=f"0..{MAX_LAG_BARS} bars")),
    "/l2d/seed": ("seed", Arg("int", 0, MAX_SEED, text=f"0..{MAX_SEED}")),
    "/l2d/figure": ("figure", Arg("str", text=f"a model label (<= {MAX_LABEL_CHARS} chars)")),
    "/l2d/meter": ("meter", Arg("int", 2, 4, text="2, 3 or 4")),
    "/l2d/tempo": ("tempo", Arg("float", *TEMPO_RANGE_BPM, text="20..400 BPM")),
    "/l2d/accent": ("accent", Arg("float", 0.0, 1.0, hi_open=True, text="0 <= A < 1")),
    "/l2d/pause": ("pause", Arg("trigger", text="none, or >= 0.5")),
    "/l2d/resume": ("resume", Arg("trigger", text="none, or >= 0.5")),
    "/l2d/stop": ("stop", Arg("trigger", text="none, or >= 0.5")),
    "/l2d/skeleton/get": ("skeleton", Arg("trigger", text="none, or >= 0.5")),
    "/l2d/status": ("status", Arg("status", text="none, >= 0.5, or a reply port 1024..65535")),
}

#: the ranges, one line per address (``l2d live --help``)
LIMITS = "; ".join(f"{a} {spec.text}" for a, (_, spec) in NAMESPACE.items() if spec.text)


@dataclass(frozen=True)
class Verdict:
    """What a message asks for: ``command`` + ``args`` when accepted; ``ignored`` for a
    trigger's release (< 0.5); otherwise ``reason`` (``bad_args`` | ``out_of_range``)
    and a short ``detail``."""

    command: str = ""
    args: tuple = ()
    ignored: bool = False
    reason: str = ""
    detail: str = ""

    @property
    def ok(self) -> bool:
        return not self.reason


def _number(v: Any) -> float | None:
    """An OSC numeric argument as a float (bools count: TouchOSC toggles), else None."""
    if isinstance(v, bool):
        return 1.0 if v else 0.0
    if isinstance(v, int | float):
        return float(v)
    return None


def _bad(reason: str, detail: str) -> Verdict:
    return Verdict(reason=reason, detail=detail[:120])


def _in_range(x: float, spec: Arg) -> bool:
    if not math.isfinite(x) or x < spec.lo:
        return False
    return x < spec.hi if spec.hi_open else x <= spec.hi


def _check_str(cmd: str, v: Any) -> Verdict:
    if not isinstance(v, str):
        return _bad("bad_args", f"expected a string, got {type(v).__name__}")
    if cmd == "mode":
        try:
            return Verdict(cmd, (normalise_mode(v),))
        except ParameterError:
            return _bad("out_of_range", f"mode must be best | likely | exchangeable: {v!r}")
    if not 0 < len(v) <= MAX_LABEL_CHARS:
        return _bad("out_of_range", f"figure label of {len(v)} chars")
    return Verdict(cmd, (v,))


def _check_number(cmd: str, spec: Arg, v: Any) -> Verdict:
    x = None if isinstance(v, bool) else _number(v)  # a bool is no fader value
    if x is None:
        return _bad("bad_args", f"expected a number, got {type(v).__name__}")
    if not _in_range(x, spec):
        return _bad("out_of_range", f"{v!r} outside {spec.text}")
    if spec.kind == "int":
        if x != math.floor(x):
            return _bad("bad_args", f"expected a whole number, got {v!r}")
        return Verdict(cmd, (int(x),))
    return Verdict(cmd, (x,))


def _check_trigger(cmd: str, spec: Arg, params: list[Any] | tuple) -> Verdict:
    """A trigger: no argument, or one number acting on >= 0.5 (a release, < 0.5, is
    ignored). ``/l2d/status`` also takes a reply port (1024..65535) as its number."""
    if not params:
        return Verdict(cmd)
    if len(params) != 1:
        return _bad("bad_args", f"{len(params)} arguments (a trigger takes 0 or 1)")
    x = _number(params[0])
    if x is None or not math.isfinite(x):
        return _bad("bad_args", f"trigger value {str(params[0])[:40]!r}")
    if x < 0.5:
        return Verdict(cmd, ignored=True)
    if spec.kind == "status" and x >= 1024:
        if x > 65535 or x != math.floor(x):
            return _bad("out_of_range", f"reply port {x:g} outside 1024..65535")
        return Verdict(cmd, (int(x),))
    return Verdict(cmd)


def validate(address: str, params: list[Any] | tuple) -> Verdict:
    """The verdict on one message to ``address`` (an exact namespace address) with
    ``params`` (python-osc's decoded arguments)."""
    entry = NAMESPACE.get(address)
    if entry is None:
        return _bad("unknown_address", address)
    cmd, spec = entry
    if spec.kind in ("trigger", "status"):
        return _check_trigger(cmd, spec, params)
    if len(params) != 1:
        return _bad("bad_args", f"{len(params)} arguments (expected 1)")
    if spec.kind == "str":
        return _check_str(cmd, params[0])
    return _check_number(cmd, spec, params[0])
