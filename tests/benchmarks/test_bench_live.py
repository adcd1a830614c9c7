"""bench_live's loopback receiver counts every datagram (real UDP on 127.0.0.1) though
it drains its socket only every few milliseconds."""

from __future__ import annotations

import socket
import time

from tests.benchmarks.bench_live import Receiver


def test_receiver_counts_every_datagram_and_the_largest() -> None:
    rx = Receiver()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for i in range(2000):  # a burst far faster than the drain period
            tx.sendto(b"x" * (10 + i % 700), ("127.0.0.1", rx.port))
        time.sleep(0.05)
    finally:
        tx.close()
        rx.close()
    assert rx.datagrams == 2000
    assert rx.max_bytes == 709
