"""OSC control server: namespace, type checks, malformed packets, loopback."""

from __future__ import annotations

import time

import pytest
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.udp_client import SimpleUDPClient

from learn2dance.realtime.control.server import ControlServer, parse_hostport, validate
from learn2dance.realtime.errors import ParameterError


def msg(addr, *args):
    b = OscMessageBuilder(address=addr)
    for a in args:
        b.add_arg(a)
    return b.build().dgram


class Sink:
    def __init__(self, cap=100):
        self.got, self.cap = [], cap

    def __call__(self, cmd, *args):
        if len(self.got) >= self.cap:
            return False
        self.got.append((cmd, args))
        return True


def test_validate_namespace():
    assert validate("/l2d/mode", ["likely"]) == ("mode", ("likely",))
    assert validate("/l2d/tempo", [120]) == ("tempo", (120.0,))
    assert validate("/l2d/accent", [0]) == ("accent", (0.0,))
    assert validate("/l2d/accent", ["0.3"]) is None
    assert validate("/l2d/lag", [2.0]) is None
    assert validate("/l2d/lag", [True]) is None
    assert validate("/l2d/pause", []) == ("pause", ())
    assert validate("/l2d/pause", [1]) is None
    assert validate("/nope", []) is None


def test_datagrams_counted_never_raise():
    q = Sink()
    srv = ControlServer(q)
    assert srv.handle_datagram(msg("/l2d/mode", "exchangeable")) == 1
    assert srv.handle_datagram(msg("/l2d/figure", "F3")) == 1
    assert srv.handle_datagram(msg("/l2d/lag", "two")) == 0  # wrong type
    assert srv.handle_datagram(msg("/l2d/unknown", 1)) == 0  # unknown address
    assert srv.handle_datagram(b"\x00garbage\xff") == 0  # malformed
    assert srv.handle_datagram(b"") == 0
    bb = OscBundleBuilder(IMMEDIATELY)
    for a in ("/l2d/pause", "/l2d/resume"):
        bb.add_content(OscMessageBuilder(address=a).build())
    assert srv.handle_datagram(bb.build().dgram) == 2
    assert q.got == [
        ("mode", ("exchangeable",)),
        ("figure", ("F3",)),
        ("pause", ()),
        ("resume", ()),
    ]
    st = srv.stats()
    assert st["accepted"] == 4 and st["rejected"] == 4
    assert st["unknown_address"] == 1 and st["bad_args"] == 1 and st["malformed"] == 2


def test_queue_full_rejected():
    srv = ControlServer(Sink(cap=2))
    n = sum(srv.handle_datagram(msg("/l2d/seed", i)) for i in range(5))
    assert n == 2 and srv.stats()["queue_full"] == 3


def test_parse_hostport():
    assert parse_hostport("9000") == ("127.0.0.1", 9000)
    assert parse_hostport("0.0.0.0:9001") == ("0.0.0.0", 9001)
    with pytest.raises(ParameterError):
        parse_hostport("host:abc")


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
        t0 = time.time()
        while len(q.got) < 2 and time.time() - t0 < 3:
            time.sleep(0.01)
    finally:
        srv.stop()
    assert q.got == [("tempo", (126.5,)), ("stop", ())]
    assert srv.rejected == 1
