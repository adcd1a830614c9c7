"""A second Ableton Link peer in its own process, for the Link clock tests.

    python -m tests.support.link_peer BPM QUANTUM SECONDS

Joins the session at BPM with QUANTUM beats per bar, waits for a peer, then prints
``READY`` and, every 50 ms, ``T <link time s> <phase>`` (its view of the bar grid), for
SECONDS; then leaves the session and prints ``LEFT``.
"""

from __future__ import annotations

import asyncio
import sys
import time


async def run(bpm: float, quantum: int, seconds: float) -> None:
    import aalink

    link = aalink.Link(bpm)
    link.quantum = quantum
    link.enabled = True
    deadline = time.monotonic() + 20.0
    while link.num_peers < 1 and time.monotonic() < deadline:
        await asyncio.sleep(0.02)
    print("READY", flush=True)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.tempo = bpm  # this peer holds the session's tempo
        print(f"T {link.time.total_seconds():.6f} {link.phase:.6f}", flush=True)
        await asyncio.sleep(0.05)
    link.enabled = False
    print("LEFT", flush=True)


if __name__ == "__main__":
    asyncio.run(run(float(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])))
