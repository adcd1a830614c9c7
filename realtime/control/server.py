"""OSC control in: steer a running ``l2d live`` from a lighting desk, TouchOSC, Max ...

Namespace (UDP, OSC 1.0; bound to 127.0.0.1 by default, ``--control HOST:PORT``):

=================  ======  ===========================================================
address            args    effect
=================  ======  ===========================================================
``/l2d/mode``      s       decoder mode: ``best`` | ``likely`` | ``exchangeable``
``/l2d/lag``       i       bars of delay of the smoothed label stream (>= 0)
``/l2d/seed``      i       re-seed the likely / exchangeable randomisation
``/l2d/figure``    s       force the next bar's figure (a model label, e.g. ``W-22-1``
                           or ``F03#1/2``); refused and reported (``--stats``
                           ``control_messages.refused_figures`` and ``messages``) when
                           the model forbids the transition from the current figure
``/l2d/meter``     i       beats per bar for the tracker: 2, 3 or 4
``/l2d/tempo``     f       tempo hint in BPM (20..400; an int is accepted)
``/l2d/accent``    f       beat accent of the motion, 0 <= A < 1 (from the next bar)
``/l2d/pause``     -       freeze the avatar (pose frames keep flowing, frozen pose)
``/l2d/resume``    -       continue dancing (the bar clock never stopped)
``/l2d/stop``      -       end the show cleanly (sinks closed, stats written)
=================  ======  ===========================================================

Anything else (an unknown address, a wrong argument type or count, a malformed packet,
a full queue) is ignored and counted in ``rejected``; nothing a sender does can crash
the engine. Bundles are unpacked. Datagrams are parsed on the server thread and handed
to the engine through its bounded queue (:meth:`Engine.submit`); the engine applies
them between two audio blocks, so no engine state is touched from this thread.
"""

from __future__ import annotations

import socket
import threading
from collections.abc import Callable
from typing import Any

from learn2dance.realtime.errors import ParameterError

#: address -> (command, accepted python types per argument)
NAMESPACE: dict[str, tuple[str, tuple[tuple[type, ...], ...]]] = {
    "/l2d/mode": ("mode", ((str,),)),
    "/l2d/lag": ("lag", ((int,),)),
    "/l2d/seed": ("seed", ((int,),)),
    "/l2d/figure": ("figure", ((str,),)),
    "/l2d/meter": ("meter", ((int,),)),
    "/l2d/tempo": ("tempo", ((float, int),)),
    "/l2d/accent": ("accent", ((float, int),)),
    "/l2d/pause": ("pause", ()),
    "/l2d/resume": ("resume", ()),
    "/l2d/stop": ("stop", ()),
}


def parse_hostport(spec: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``"HOST:PORT"`` or ``"PORT"`` -> (host, port). Raises ParameterError."""
    s = str(spec).strip()
    host, _, port = s.rpartition(":")
    host = host or default_host
    try:
        p = int(port)
    except ValueError:
        raise ParameterError(f"expected HOST:PORT, got {spec!r}") from None
    if not 0 <= p <= 65535:
        raise ParameterError(f"port must be 0..65535, got {p} in {spec!r}")
    return host, p


def validate(address: str, params: list[Any]) -> tuple[str, tuple] | None:
    """(command, args) for a well-formed control message, else None."""
    spec = NAMESPACE.get(address)
    if spec is None:
        return None
    cmd, types = spec
    if len(params) != len(types):
        return None
    out = []
    for v, ok in zip(params, types, strict=True):
        if isinstance(v, bool) or not isinstance(v, ok):
            return None
        out.append(v)
    if cmd in ("tempo", "accent"):
        out[0] = float(out[0])
    return cmd, tuple(out)


class ControlServer:
    """Receive OSC control datagrams and forward valid commands to ``submit(cmd, *args)``
    (the engine's bounded queue; returns False when full).

    ``handle_datagram(bytes)`` is the whole logic and needs no network (tests use it);
    :meth:`start` runs it on a UDP socket in a daemon thread.
    """

    def __init__(
        self, submit: Callable[..., bool], host: str = "127.0.0.1", port: int = 9010
    ) -> None:
        self.submit = submit
        self.host = host
        self.port = int(port)
        self.accepted = 0
        self.rejected = 0
        self.by_reason: dict[str, int] = {
            "unknown_address": 0,
            "bad_args": 0,
            "malformed": 0,
            "queue_full": 0,
        }
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def _reject(self, why: str) -> None:
        self.rejected += 1
        self.by_reason[why] = self.by_reason.get(why, 0) + 1

    def handle_message(self, address: str, params: list[Any]) -> bool:
        v = validate(address, params)
        if v is None:
            self._reject("unknown_address" if address not in NAMESPACE else "bad_args")
            return False
        if not self.submit(v[0], *v[1]):
            self._reject("queue_full")
            return False
        self.accepted += 1
        return True

    def handle_datagram(self, data: bytes) -> int:
        """Parse one datagram (message or bundle); returns how many commands it queued."""
        from pythonosc.osc_bundle import OscBundle
        from pythonosc.osc_message import OscMessage

        n = 0
        try:
            if OscBundle.dgram_is_bundle(data):
                items = _flatten(OscBundle(data))
            else:
                items = [OscMessage(data)]
        except Exception:  # noqa: BLE001 - any parse error is a malformed packet
            self._reject("malformed")
            return 0
        for m in items:
            try:
                n += bool(self.handle_message(m.address, list(m.params)))
            except Exception:  # noqa: BLE001
                self._reject("malformed")
        return n

    # ------------------------------------------------------------------ network
    def start(self) -> tuple[str, int]:
        """Bind and serve in a daemon thread; returns the bound (host, port)."""
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((self.host, self.port))
        except OSError as e:
            s.close()
            raise ParameterError(f"--control {self.host}:{self.port}: cannot bind ({e})") from e
        s.settimeout(0.2)
        self._sock = s
        self.port = s.getsockname()[1]
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name="l2d-control", daemon=True)
        self._thread.start()
        return self.host, self.port

    def _serve(self) -> None:
        s = self._sock
        while not self._stop.is_set() and s is not None:
            try:
                data, _ = s.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                break
            self.handle_datagram(data)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def stats(self) -> dict:
        return {"accepted": self.accepted, "rejected": self.rejected, **self.by_reason}


def _flatten(bundle: Any) -> list:
    out = []
    for c in bundle:
        if hasattr(c, "address"):
            out.append(c)
        else:
            out.extend(_flatten(c))
    return out
