"""OSC control server: namespace, artists' tools' argument shapes, patterns, bundles,
bounded parsing, counting, status replies, allow-list, loopback."""

from __future__ import annotations

import socket
import struct
import time

import pytest
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.udp_client import SimpleUDPClient

from learn2dance.realtime.control.namespace import validate
from learn2dance.realtime.control.server import ControlServer, parse_allow, parse_hostport
from learn2dance.realtime.errors import ParameterError

ME = ("127.0.0.1", 50000)


def msg(addr, *args):
    b = OscMessageBuilder(address=addr)
    for a in args:
        b.add_arg(a)
    return b.build().dgram


def bundle(*elems):
    """An OSC bundle (immediately) of message or bundle datagrams."""
    head = OscBundleBuilder(IMMEDIATELY).build().dgram[:16]
    return head + b"".join(struct.pack(">i", len(e)) + e for e in elems)


class Sink:
    def __init__(self, cap=100):
        self.got, self.cap = [], cap

    def __call__(self, cmd, *args):
        if len(self.got) >= self.cap:
            return False
        self.got.append((cmd, args))
        return True


def check_invariant(srv):
    st = srv.stats()
    assert st["accepted"] + st["rejected"] == st["datagrams"]
    return st


def test_validate_namespace():
    assert validate("/l2d/mode", ["likely"]).args == ("likely",)
    assert validate("/l2d/tempo", [120]).args == (120.0,)
    assert validate("/l2d/accent", [0]).args == (0.0,)
    assert validate("/l2d/accent", ["0.3"]).reason == "bad_args"
    assert validate("/l2d/lag", [True]).reason == "bad_args"
    assert validate("/nope", []).reason == "unknown_address"


def test_artists_tools_argument_shapes():
    """TouchOSC faders / TouchDesigner CHOPs send floats; buttons 1.0 then 0.0."""
    assert validate("/l2d/lag", [2.0]).args == (2,)
    assert validate("/l2d/meter", [3.0]).args == (3,)
    assert validate("/l2d/lag", [2.5]).reason == "bad_args"  # not a whole number
    assert validate("/l2d/tempo", [126]).args == (126.0,)
    for trig in ("/l2d/pause", "/l2d/resume", "/l2d/stop", "/l2d/skeleton/get"):
        assert validate(trig, []).ok and not validate(trig, []).ignored
        assert validate(trig, [1.0]).ok and not validate(trig, [1.0]).ignored
        assert validate(trig, [1]).ok and not validate(trig, [1]).ignored
        rel = validate(trig, [0.0])
        assert rel.ok and rel.ignored  # a release: ignored, not rejected
        assert validate(trig, [1.0, 2.0]).reason == "bad_args"
        assert validate(trig, ["go"]).reason == "bad_args"


@pytest.mark.parametrize(
    "addr,val",
    [
        ("/l2d/lag", -1),
        ("/l2d/lag", 65),
        ("/l2d/lag", 1_000_000_000),
        ("/l2d/lag", 2**63 - 1),
        ("/l2d/seed", -3),
        ("/l2d/seed", 2**40),
        ("/l2d/meter", 5),
        ("/l2d/meter", 1.0),
        ("/l2d/tempo", 10.0),
        ("/l2d/tempo", float("nan")),
        ("/l2d/tempo", float("inf")),
        ("/l2d/accent", 1.0),
        ("/l2d/accent", -0.1),
        ("/l2d/figure", "x" * 65),
        ("/l2d/figure", ""),
        ("/l2d/mode", "fastest"),
        ("/l2d/status", 70000),
    ],
)
def test_out_of_range_values_rejected(addr, val):
    v = validate(addr, [val])
    assert v.reason == "out_of_range", v


def test_datagrams_counted_never_raise():
    q = Sink()
    srv = ControlServer(q)
    assert srv.handle_datagram(msg("/l2d/mode", "exchangeable"), ME) == 1
    assert srv.handle_datagram(msg("/l2d/figure", "F3"), ME) == 1
    assert srv.handle_datagram(msg("/l2d/lag", "two"), ME) == 0  # wrong type
    assert srv.handle_datagram(msg("/l2d/unknown", 1), ME) == 0  # unknown address
    assert srv.handle_datagram(b"\x00garbage\xff", ME) == 0  # malformed
    assert srv.handle_datagram(b"", ME) == 0
    assert srv.handle_datagram(msg("/l2d/pause", 0.0), ME) == 0  # release: ignored
    assert srv.handle_datagram(bundle(msg("/l2d/pause"), msg("/l2d/resume", 1.0)), ME) == 2
    assert q.got == [
        ("mode", ("exchangeable",)),
        ("figure", ("F3",)),
        ("pause", ()),
        ("resume", ()),
    ]
    st = check_invariant(srv)
    assert st["datagrams"] == 8 and st["accepted"] == 4 and st["rejected"] == 4
    assert st["unknown_address"] == 1 and st["bad_args"] == 1 and st["malformed"] == 2
    assert st["messages"] == {"accepted": 4, "ignored": 1, "rejected": 2}


def test_queue_full_rejected_once():
    srv = ControlServer(Sink(cap=2))
    n = sum(srv.handle_datagram(msg("/l2d/seed", i), ME) for i in range(5))
    st = check_invariant(srv)
    assert n == 2 and st["queue_full"] == 3 and st["rejected"] == 3


def _bundle_with_element_size(size: int) -> bytes:
    inner = msg("/l2d/stop")
    return b"#bundle\x00" + b"\x00" * 7 + b"\x01" + struct.pack(">i", size) + inner


@pytest.mark.parametrize("size", [-4, -1, 0, 3, 10**6])
def test_bad_bundle_element_size_is_one_rejected_datagram(size):
    """Issue 23: a bundle element of size -4 made python-osc's parser loop forever."""
    srv = ControlServer(Sink())
    t0 = time.perf_counter()
    assert srv.handle_datagram(_bundle_with_element_size(size), ME) == 0
    assert time.perf_counter() - t0 < 0.1
    st = check_invariant(srv)
    assert st["malformed"] == 1 and st["rejected"] == 1


def test_nested_and_oversized_bundles_bounded():
    srv = ControlServer(Sink(cap=1000))
    deep = msg("/l2d/pause")
    for _ in range(6):
        deep = bundle(deep)
    assert srv.handle_datagram(deep, ME) == 0  # nested deeper than packets.MAX_DEPTH
    many = bundle(*[msg("/l2d/seed", i) for i in range(100)])
    assert srv.handle_datagram(many, ME) == 0  # more than packets.MAX_MESSAGES
    ok = bundle(bundle(msg("/l2d/pause")), msg("/l2d/resume"))
    assert srv.handle_datagram(ok, ME) == 2
    st = check_invariant(srv)
    assert st["malformed"] == 2 and st["accepted"] == 1


def test_address_patterns_through_the_dispatcher():
    q = Sink()
    srv = ControlServer(q)
    assert srv.resolve("/l2d/{pause,resume}") == ["/l2d/pause", "/l2d/resume"]
    assert srv.resolve("/l2d/s?op") == ["/l2d/stop"]
    assert srv.resolve("/l2d/[lm]ag") == ["/l2d/lag"]
    assert set(srv.resolve("/l2d/*")) >= {"/l2d/mode", "/l2d/stop", "/l2d/tempo"}
    assert srv.resolve("/l2d/" + "*" * 40) == []  # too many wildcards: no regex blow-up
    assert srv.handle_datagram(msg("/l2d/s?op", 1.0), ME) == 1
    assert srv.handle_datagram(msg("/l2d/[lm]ag", 3.0), ME) == 1
    # a pattern whose addresses do not all take the argument is rejected whole
    assert srv.handle_datagram(msg("/l2d/*", 1.0), ME) == 0
    assert srv.handle_datagram(msg("/x/*"), ME) == 0
    assert q.got == [("stop", ()), ("lag", (3,))]
    st = check_invariant(srv)
    assert st["unknown_address"] == 1


def test_allow_list_and_rate_limit():
    q = Sink(cap=10_000)
    srv = ControlServer(q, allow=parse_allow("127.0.0.1"), rate_per_s=1.0, rate_burst=5)
    assert srv.handle_datagram(msg("/l2d/pause"), ("10.0.0.7", 9000)) == 0
    got = [srv.handle_datagram(msg("/l2d/seed", i), ME) for i in range(50)]
    assert sum(got) <= 6  # the burst, plus at most one token refilled
    assert srv.handle_datagram(msg("/l2d/stop", 1.0), ME) == 1  # stop is parsed anyway
    st = check_invariant(srv)
    assert st["sender_not_allowed"] == 1 and st["rate_limited"] >= 44
    with pytest.raises(ParameterError):
        parse_allow("not-an-ip")


def test_parse_hostport():
    assert parse_hostport("9000") == ("127.0.0.1", 9000)
    assert parse_hostport("0.0.0.0:9001") == ("0.0.0.0", 9001)
    with pytest.raises(ParameterError):
        parse_hostport("host:abc")


class FakeStatus:
    mode, clock, tempo_bpm, bar, figure, next_figure = "best", "audio", 126.5, 7, "F1", "F2"


def _udp_listener():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(3.0)
    return s


def _wait(pred, timeout=3.0):
    t0 = time.time()
    while not pred() and time.time() - t0 < timeout:
        time.sleep(0.01)


@pytest.mark.osc
def test_udp_loopback_bound_to_localhost():
    q = Sink()
    srv = ControlServer(q, port=0)
    host, port = srv.start()
    try:
        assert host == "127.0.0.1"
        c = SimpleUDPClient(host, port)
        c.send_message("/l2d/tempo", 126.5)
        c.send_message("/l2d/bogus", 1)
        c.send_message("/l2d/stop", [])
        _wait(lambda: srv.datagrams >= 3)
    finally:
        srv.stop()
    assert q.got == [("tempo", (126.5,)), ("stop", ())]
    st = check_invariant(srv)
    assert st["rejected"] == 1 and st["kernel_dropped"] == 0


@pytest.mark.osc
def test_touchosc_and_touchdesigner_shaped_messages_over_udp():
    """As TouchOSC sends them (fader floats, button 1.0 press / 0.0 release) and as
    TouchDesigner's OSC Out CHOP sends them (one bundle per cook, one float per channel),
    with python-osc's client over real UDP; /l2d/status answered to the asker's port."""
    q = Sink()
    srv = ControlServer(q, port=0, status=FakeStatus)
    host, port = srv.start()
    reply = _udp_listener()
    try:
        touchosc = SimpleUDPClient(host, port)
        touchosc.send_message("/l2d/lag", 2.0)  # fader
        touchosc.send_message("/l2d/meter", 3.0)
        touchosc.send_message("/l2d/pause", 1.0)  # button press ...
        touchosc.send_message("/l2d/pause", 0.0)  # ... and release
        touchosc.send_message("/l2d/resume", 1.0)
        td = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        td.sendto(bundle(msg("/l2d/tempo", 124.0), msg("/l2d/accent", 0.25)), (host, port))
        td.close()
        asker = SimpleUDPClient(host, port)
        asker.send_message("/l2d/status", float(reply.getsockname()[1]))
        got = OscMessage(reply.recvfrom(2048)[0])
        touchosc.send_message("/l2d/stop", 1.0)
        _wait(lambda: srv.datagrams >= 8)
    finally:
        reply.close()
        srv.stop()
    assert got.address == "/l2d/status"
    assert list(got.params) == ["best", "audio", 126.5, 7, "F1", "F2"]
    assert q.got == [
        ("lag", (2,)),
        ("meter", (3,)),
        ("pause", ()),
        ("resume", ()),
        ("tempo", (124.0,)),
        ("accent", (0.25,)),
        ("stop", ()),
    ]
    st = check_invariant(srv)
    assert st["datagrams"] == 8 and st["rejected"] == 0
    assert st["messages"]["ignored"] == 1 and st["status_replies"] == 1


def test_help_states_the_ranges_the_server_checks():
    from learn2dance.realtime.cli.live import CONTROL_RANGES
    from learn2dance.realtime.control.namespace import MAX_LAG_BARS, MAX_SEED, NAMESPACE

    assert f"/l2d/lag 0..{MAX_LAG_BARS} bars" in CONTROL_RANGES
    assert f"/l2d/seed 0..{MAX_SEED}" in CONTROL_RANGES
    for addr, (_, spec) in NAMESPACE.items():
        assert addr in CONTROL_RANGES
        if spec.kind in ("int", "float"):
            assert f"{addr} {spec.text}" in CONTROL_RANGES


def test_rate_budget_counts_messages_and_patterns():
    """A bundle of many messages, or of address patterns (each compiles a regular
    expression), costs more of the budget than one plain message."""
    from learn2dance.realtime.control.server import PATTERN_COST

    srv = ControlServer(Sink(cap=10_000), rate_per_s=1e-9, rate_burst=2 * PATTERN_COST)
    assert srv.handle_datagram(bundle(msg("/l2d/s?op", 0.0), msg("/l2d/p*", 0.0)), ME) == 0
    assert srv.stats()["rate_limited"] == 1  # 1 + 1 + 2 * PATTERN_COST > the burst
    assert srv.handle_datagram(bundle(*[msg("/l2d/seed", i) for i in range(10)]), ME) == 10
    assert srv.handle_datagram(bundle(*[msg("/l2d/seed", i) for i in range(10)]), ME) == 0
    assert srv.handle_datagram(msg("/l2d/stop"), ME) == 1  # always heard
    check_invariant(srv)
