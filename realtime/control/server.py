"""OSC control in: steer a running ``l2d live`` from TouchOSC, TouchDesigner, Max, a
lighting desk ...

UDP, OSC 1.0, bound to 127.0.0.1 unless another interface is asked for (``--control
HOST:PORT``), optionally only from listed senders (``--control-allow``). The namespace,
its arguments and their ranges are in :mod:`.namespace` and docs/control.md.

One datagram is handled in bounded work (:func:`handle_datagram`):

1. a sender not on the allow-list, or a datagram over the rate budget
   (:data:`RATE_PER_S` messages per second, bursts of :data:`RATE_BURST`, a message with
   an address pattern costing :data:`PATTERN_COST`; a ``/l2d/stop`` datagram is handled
   even then), is rejected (unparsed when the budget is empty);
2. :mod:`.packets` splits it into messages (a malformed or oversized bundle is one
   rejected datagram);
3. each message's address pattern (``*``, ``?``, ``[...]``, ``{a,b}``, at most
   :data:`MAX_WILDCARDS` wildcards) is matched by python-osc's ``Dispatcher``;
   :func:`.namespace.validate` checks the arguments of every address it matches;
4. the commands go to the engine's bounded queue (``submit``); the engine applies a
   bounded number per audio block; ``/l2d/status`` is answered from here (to the sender).

A datagram is *accepted* when all its messages were (a trigger's 0.0 release counts as
accepted and ``ignored``), else *rejected* with the first reason: ``accepted + rejected
== datagrams``. Messages are counted too (``messages``), and ``kernel_dropped`` counts
the datagrams the operating system dropped before they were read (Linux
``SO_RXQ_OVFL``). Rejections are logged (``learn2dance.control``) at most once a second,
truncated. No engine state is touched from this thread except :meth:`Engine.status`'s
read-only snapshot.
"""

from __future__ import annotations

import logging
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

from learn2dance.realtime.control.namespace import NAMESPACE, Verdict, validate
from learn2dance.realtime.control.packets import PacketError, parse_message, split_datagram
from learn2dance.realtime.errors import ParameterError

log = logging.getLogger("learn2dance.control")

RATE_PER_S = 1000.0  #: messages handled per second (token bucket)
RATE_BURST = 500.0  #: bucket size
PATTERN_COST = 8.0  #: tokens of a message whose address is a pattern (or unknown)
STATUS_PER_S = 50.0  #: /l2d/status replies per second at most
MAX_WILDCARDS = 8  #: ``*`` / ``?`` / ``[`` / ``{`` in one address pattern
LOG_EVERY_S = 1.0  #: at most one rejection log line per second
_SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)  # Linux
REASONS = (
    "unknown_address",
    "bad_args",
    "out_of_range",
    "malformed",
    "queue_full",
    "rate_limited",
    "sender_not_allowed",
)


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


def parse_allow(spec: str | Iterable[str] | None) -> frozenset[str] | None:
    """``--control-allow``: comma-separated IPv4 addresses -> a set (None: anyone)."""
    if spec is None:
        return None
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    out = set()
    for raw in items:
        a = raw.strip()
        if not a:
            continue
        try:
            socket.inet_aton(a)
        except OSError:
            raise ParameterError(f"--control-allow: {a!r} is not an IPv4 address") from None
        out.add(a)
    if not out:
        raise ParameterError("--control-allow: no address given")
    return frozenset(out)


def _dispatcher() -> Any:
    """python-osc's Dispatcher with every namespace address mapped (its handler's one
    argument is the address, so a pattern resolves to the addresses it matches)."""
    from pythonosc.dispatcher import Dispatcher

    d = Dispatcher()
    for address in NAMESPACE:
        d.map(address, _no_call, address)
    return d


def _no_call(*_: Any) -> None:  # the handlers are looked up, never invoked
    return None


def _wildcards(pattern: str) -> int:
    return sum(pattern.count(c) for c in "*?[{")


def status_args(st: Any) -> list[Any]:
    """The ``/l2d/status`` reply: mode, clock, tempo (BPM), bar, figure, next figure."""
    return [
        str(getattr(st, "mode", "")),
        str(getattr(st, "clock", "audio") or "audio"),
        float(getattr(st, "tempo_bpm", 0.0) or 0.0),
        int(getattr(st, "bar", -1)),
        str(getattr(st, "figure", "") or ""),
        str(getattr(st, "next_figure", "") or ""),
    ]


class _RateLimiter:
    """A token bucket: ``take()`` is True while the rate allows."""

    def __init__(self, per_s: float, burst: float) -> None:
        self.per_s, self.burst = float(per_s), float(burst)
        self.tokens, self.t = float(burst), time.monotonic()

    def take(self, n: float = 1.0) -> bool:
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.t) * self.per_s)
        self.t = now
        if self.tokens >= n:
            self.tokens -= n
            return True
        return False


class ControlServer:
    """Receive OSC control datagrams and forward valid commands to ``submit(cmd, *args)``
    (the engine's bounded queue; returns False when full). ``status`` (optional, e.g.
    ``Engine.status``) answers ``/l2d/status``; ``allow`` limits the senders.

    ``handle_datagram(bytes, sender)`` is the whole logic and needs no network (tests use
    it); :meth:`start` runs it on a UDP socket in a daemon thread.
    """

    def __init__(
        self,
        submit: Callable[..., bool],
        host: str = "127.0.0.1",
        port: int = 9010,
        *,
        status: Callable[[], Any] | None = None,
        allow: frozenset[str] | None = None,
        rate_per_s: float = RATE_PER_S,
        rate_burst: float = RATE_BURST,
    ) -> None:
        self.submit = submit
        self.status = status
        self.allow = allow
        self.host = host
        self.port = int(port)
        self.datagrams = self.accepted = self.rejected = 0
        self.kernel_dropped = 0
        self.messages = {"accepted": 0, "ignored": 0, "rejected": 0}
        self.by_reason: dict[str, int] = dict.fromkeys(REASONS, 0)
        self.status_replies = 0
        self._dispatch = _dispatcher()
        self._rate = _RateLimiter(rate_per_s, rate_burst)
        self._status_rate = _RateLimiter(STATUS_PER_S, STATUS_PER_S)
        self._log_next = 0.0
        self._log_suppressed = 0
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    # ------------------------------------------------------------------ counting
    def _reject(self, why: str, detail: str = "", sender: Any = None) -> int:
        self.rejected += 1
        self.by_reason[why] = self.by_reason.get(why, 0) + 1
        now = time.monotonic()
        if now < self._log_next:
            self._log_suppressed += 1
            return 0
        self._log_next = now + LOG_EVERY_S
        more = f" (+{self._log_suppressed} more rejected)" if self._log_suppressed else ""
        self._log_suppressed = 0
        log.warning("control datagram from %s rejected: %s %s%s", sender, why, detail[:120], more)
        return 0

    # ------------------------------------------------------------------ parsing
    def resolve(self, pattern: str) -> list[str]:
        """The namespace addresses an OSC address pattern matches (python-osc's
        Dispatcher); [] for none or for a pattern with too many wildcards."""
        if _wildcards(pattern) > MAX_WILDCARDS:
            return []
        return [h.args[0] for h in self._dispatch.handlers_for_address(pattern)]

    def verdicts(self, pattern: str, params: list[Any]) -> list[tuple[str, Verdict]]:
        """(address, verdict) for every address ``pattern`` matches; one
        ``unknown_address`` verdict when it matches none."""
        if pattern in NAMESPACE:  # the usual case: no pattern to match
            return [(pattern, validate(pattern, params))]
        addrs = self.resolve(pattern)
        if not addrs:
            return [(pattern, Verdict(reason="unknown_address", detail=pattern[:120]))]
        return [(a, validate(a, params)) for a in addrs]

    def handle_message(self, address: str, params: list[Any], sender: Any = None) -> str:
        """Validate and queue one message (all the addresses its pattern matches, or
        none). Returns "" when accepted, else the reason (the datagram is not counted)."""
        vs = self.verdicts(address, params)
        bad = next((v for _, v in vs if not v.ok), None)
        if bad is not None:
            self.messages["rejected"] += 1
            return bad.reason
        acted = [v for _, v in vs if not v.ignored]
        if not acted:
            self.messages["ignored"] += 1
            return ""
        for v in acted:
            if not self._act(v, sender):
                self.messages["rejected"] += 1
                return "queue_full"
        self.messages["accepted"] += 1
        return ""

    def _act(self, v: Verdict, sender: Any) -> bool:
        if v.command == "status":
            self._reply_status(sender, v.args[0] if v.args else None)
            return True
        if v.command == "skeleton":
            return bool(self.submit("skeleton", sender))
        return bool(self.submit(v.command, *v.args))

    def handle_datagram(self, data: bytes, sender: Any = None) -> int:
        """Handle one datagram (message or bundle) from ``sender`` ((host, port) or
        None); returns how many of its messages were acted on (queued or answered; a
        release is not). Never raises."""
        self.datagrams += 1
        host = sender[0] if sender else None
        if self.allow is not None and host not in self.allow:
            return self._reject("sender_not_allowed", str(host), sender)
        stop = data.startswith(b"/l2d/stop")
        if not self._rate.take() and not stop:
            return self._reject("rate_limited", "", sender)
        try:
            packets = split_datagram(data)
            msgs = [parse_message(p) for p in packets]
        except PacketError as e:
            return self._reject("malformed", str(e), sender)
        # the rest of the datagram's cost: one token per further message, PATTERN_COST
        # per address pattern (matching one compiles a regular expression)
        cost = len(msgs) - 1 + sum(PATTERN_COST for a, _ in msgs if a not in NAMESPACE)
        if cost and not self._rate.take(cost) and not stop:
            return self._reject("rate_limited", f"{len(msgs)} messages", sender)
        acted0 = self.messages["accepted"]
        bad: tuple[str, str] | None = None
        for address, params in msgs:
            try:
                why = self.handle_message(address, params, sender)
            except Exception as e:  # noqa: BLE001 - a bug here must not stop the port
                self.messages["rejected"] += 1
                why = "malformed"
                log.debug("control message %r: %s", address[:60], e)
            if why and bad is None:
                bad = (why, address[:60])
        n = self.messages["accepted"] - acted0
        if bad is not None:
            self._reject(bad[0], bad[1], sender)
            return n
        self.accepted += 1
        return n

    # ------------------------------------------------------------------ status
    def _reply_status(self, sender: Any, port: int | None) -> None:
        if self.status is None or sender is None or self._sock is None:
            return
        if not self._status_rate.take():
            return
        from pythonosc.osc_message_builder import OscMessageBuilder

        try:
            b = OscMessageBuilder(address="/l2d/status")
            for a in status_args(self.status()):
                b.add_arg(a)
            self._sock.sendto(b.build().dgram, (sender[0], port or sender[1]))
            self.status_replies += 1
        except Exception as e:  # noqa: BLE001 - a reply that fails is only lost
            log.debug("/l2d/status reply to %s failed: %s", sender, e)

    # ------------------------------------------------------------------ network
    def start(self) -> tuple[str, int]:
        """Bind and serve in a daemon thread; returns the bound (host, port)."""
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((self.host, self.port))
        except OSError as e:
            s.close()
            raise ParameterError(f"--control {self.host}:{self.port}: cannot bind ({e})") from e
        try:
            s.setsockopt(socket.SOL_SOCKET, _SO_RXQ_OVFL, 1)
        except OSError:
            pass  # not Linux: kernel drops stay uncounted
        s.settimeout(0.2)
        self._sock = s
        self.port = s.getsockname()[1]
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name="l2d-control", daemon=True)
        self._thread.start()
        return self.host, self.port

    def _serve(self) -> None:
        s = self._sock
        space = socket.CMSG_SPACE(4)
        while not self._stop.is_set() and s is not None:
            try:
                data, anc, _, sender = s.recvmsg(65536, space)
            except TimeoutError:
                continue
            except OSError:
                break
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == _SO_RXQ_OVFL and len(payload) >= 4:
                    self.kernel_dropped = struct.unpack("=I", payload[:4])[0]
            self.handle_datagram(data, sender)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def stats(self) -> dict:
        return {
            "datagrams": self.datagrams,
            "accepted": self.accepted,
            "rejected": self.rejected,
            "kernel_dropped": self.kernel_dropped,
            "messages": dict(self.messages),
            "status_replies": self.status_replies,
            **self.by_reason,
        }
