"""Fuzz harness of the OSC control parser and dispatcher (hypothesis, bounded examples).

Properties, for any datagram (random bytes, mutated real datagrams, python-osc messages
with random addresses, patterns and arguments, bundles with random element sizes and
nesting): ``handle_datagram`` never raises, returns quickly, keeps ``accepted +
rejected == datagrams``, and everything it queues is a namespace command whose
arguments are inside the documented ranges.
"""

from __future__ import annotations

import logging
import math
import struct
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from learn2dance.realtime.control.namespace import NAMESPACE
from learn2dance.realtime.control.server import ControlServer

pytestmark = pytest.mark.fuzz

#: examples per property (CI: the whole module takes a few seconds)
EXAMPLES = 300
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
SENDER = ("127.0.0.1", 40000)
BY_COMMAND = {cmd: spec for cmd, spec in NAMESPACE.values()}


@pytest.fixture(autouse=True, scope="module")
def _quiet_control_log():
    """Every example is a new server, so each logs its first rejection: keep them out."""
    lg = logging.getLogger("learn2dance.control")
    old = lg.level
    lg.setLevel(logging.ERROR)
    yield
    lg.setLevel(old)


class Sink:
    def __init__(self) -> None:
        self.got: list[tuple[str, tuple]] = []

    def __call__(self, cmd: str, *args: object) -> bool:
        self.got.append((cmd, args))
        return len(self.got) < 10_000


def _in_range(cmd: str, args: tuple) -> bool:
    """A queued command is a namespace command with arguments in its documented range."""
    if cmd == "skeleton":
        return len(args) == 1
    spec = BY_COMMAND[cmd]
    if spec.kind == "trigger":
        return args == ()
    (v,) = args
    if spec.kind == "str":
        return isinstance(v, str) and 0 < len(v) <= 64
    if spec.kind == "int" and (not isinstance(v, int) or isinstance(v, bool)):
        return False
    ok_hi = v < spec.hi if spec.hi_open else v <= spec.hi
    return math.isfinite(v) and spec.lo <= v and ok_hi


def _check(data: bytes) -> None:
    sink = Sink()
    srv = ControlServer(sink, rate_per_s=1e9, rate_burst=1e9)
    t0 = time.perf_counter()
    srv.handle_datagram(data, SENDER)
    assert time.perf_counter() - t0 < 0.5, len(data)
    s = srv.stats()
    assert s["accepted"] + s["rejected"] == s["datagrams"] == 1
    m = s["messages"]
    assert sum(m.values()) <= 64
    for cmd, args in sink.got:
        assert _in_range(cmd, args), (cmd, args)


ADDRESSES = list(NAMESPACE) + [
    "/l2d/*",
    "/l2d/s?op",
    "/l2d/{pause,resume,stop}",
    "/l2d/[lm]ag",
    "/l2d/[!a-l]*",
    "/l2d/skeleton/*",
    "/l2d//stop",
    "/" + "*" * 30,
    "/l2d/{",
    "/l2d/[",
    "/x",
]
ARGS = st.one_of(
    st.integers(min_value=-(2**31), max_value=2**31 - 1),
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=80),
    st.binary(min_size=1, max_size=40),
    st.none(),
)


def _pad(b: bytes) -> bytes:
    b += b"\x00"
    return b + b"\x00" * (-len(b) % 4)


def _arg(a: object) -> tuple[str, bytes]:
    """(type tag, bytes) of one OSC argument, encoded by hand (python-osc's builder
    refuses some of what a hostile sender can send)."""
    if a is None:
        return "N", b""
    if isinstance(a, bool):
        return ("T" if a else "F"), b""
    if isinstance(a, int):
        return ("i", struct.pack(">i", a)) if -(2**31) <= a < 2**31 else ("h", struct.pack(">q", a))
    if isinstance(a, float):
        if math.isfinite(a) and abs(a) > 3e38:  # beyond float32: a double
            return "d", struct.pack(">d", a)
        return "f", struct.pack(">f", a)
    if isinstance(a, bytes):
        return "b", struct.pack(">i", len(a)) + a + b"\x00" * (-len(a) % 4)
    return "s", _pad(str(a).encode("utf-8", "replace"))


def _message(address: str, args: list) -> bytes:
    enc = [_arg(a) for a in args]
    tags = "," + "".join(t for t, _ in enc)
    return (
        _pad(address.encode("utf-8", "replace")) + _pad(tags.encode()) + b"".join(b for _, b in enc)
    )


messages = st.builds(
    _message,
    st.one_of(st.sampled_from(ADDRESSES), st.text(min_size=1, max_size=40).map("/".__add__)),
    st.lists(ARGS, max_size=3),
)


def _bundle(elems: list[bytes], sizes: list[int | None]) -> bytes:
    """A bundle of ``elems``; a size of None is the true size, else a lie."""
    out = b"#bundle\x00" + b"\x00" * 7 + b"\x01"
    for e, sz in zip(elems, sizes, strict=False):
        out += struct.pack(">i", len(e) if sz is None else sz) + e
    return out


bundles = st.recursive(
    messages,
    lambda inner: st.builds(
        _bundle,
        st.lists(inner, min_size=1, max_size=4),
        st.lists(
            st.one_of(st.none(), st.none(), st.integers(min_value=-(2**31), max_value=2**31 - 1)),
            min_size=4,
            max_size=4,
        ),
    ),
    max_leaves=12,
)


@FUZZ
@given(st.binary(max_size=512))
def test_random_bytes(data):
    _check(data)


@FUZZ
@given(messages)
def test_messages_with_random_addresses_patterns_and_arguments(data):
    _check(data)


@FUZZ
@given(bundles)
def test_bundles_nested_and_with_lying_sizes(data):
    _check(data)


@FUZZ
@given(bundles, st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 255)), max_size=6))
def test_mutated_datagrams(data, flips):
    b = bytearray(data)
    for pos, val in flips:
        if b:
            b[pos % len(b)] = val
    _check(bytes(b))
    _check(bytes(b[: len(b) // 2]))
