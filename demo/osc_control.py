#!/usr/bin/env python3
"""Drive a running show over OSC, as TouchDesigner, Max or a lighting desk would.

Start a show that listens for control (127.0.0.1:9010), for example::

    l2d live l2d-demo/model --input l2d-demo/demo_track.wav --speed 1 --play --window --control 9010
    l2d demo                      # the window demo listens on 127.0.0.1:9010 too

then send it commands (one per call, or a timed cue list)::

    python demo/osc_control.py figure F03        # force the next bar's figure
    python demo/osc_control.py mode likely       # best | likely | exchangeable
    python demo/osc_control.py lag 2             # smoothed-stream lag (bars)
    python demo/osc_control.py seed 7            # re-seed likely / exchangeable
    python demo/osc_control.py meter 3           # beats per bar for the tracker
    python demo/osc_control.py tempo 120         # tempo hint (BPM)
    python demo/osc_control.py accent 0.4        # beat accent of the motion (0..<1)
    python demo/osc_control.py pause | resume | stop
    python demo/osc_control.py cues              # a short scripted show (see CUES)
    python demo/osc_control.py listen            # print /l2d/bar, /l2d/tempo from the show

A forced figure that the model's grammar forbids after the current one is refused and
reported by the show (``l2d live --stats``: control_messages.refused_figures).

The same messages from other tools
----------------------------------
TouchDesigner: an **OSC Out DAT** (Network Address 127.0.0.1, Network Port 9010,
Protocol UDP), then in a Script/Execute DAT or a Panel callback::

    op('oscout1').sendOSC('/l2d/figure', ['F03'])
    op('oscout1').sendOSC('/l2d/mode', ['likely'])
    op('oscout1').sendOSC('/l2d/pause', [])

(an **OSC Out CHOP** sends channels as floats: ``/l2d/lag``, ``/l2d/meter``,
``/l2d/tempo``, ``/l2d/accent`` and the triggers take them; strings need the DAT; see
docs/control.md). To receive the show, an **OSC In DAT** on port 9000 lists
``/l2d/bar`` (bar, time, figure, next figure) and ``/l2d/beat``; an OSC In CHOP on the
same port gives the numeric channels (``/l2d/root``, ``/l2d/tempo``).

Max/MSP: message boxes into ``[udpsend 127.0.0.1 9010]``: ``[/l2d/figure F03(``,
``[/l2d/mode likely(``, ``[/l2d/lag 2(``, ``[/l2d/tempo 120.(`` (a float: the trailing
dot), ``[/l2d/pause(``. Receive with ``[udpreceive 9000]`` -> ``[route /l2d/bar /l2d/beat]``.
``demo/l2d_control.maxpat`` is that patch (open it in Max 8 or later).
"""

from __future__ import annotations

import argparse
import sys
import time

#: a scripted show: (seconds after start, address, arguments)
CUES: list[tuple[float, str, list]] = [
    (0.0, "/l2d/mode", ["best"]),
    (4.0, "/l2d/figure", ["F03"]),
    (8.0, "/l2d/mode", ["likely"]),
    (8.0, "/l2d/seed", [7]),
    (12.0, "/l2d/pause", []),
    (14.0, "/l2d/resume", []),
    (18.0, "/l2d/mode", ["exchangeable"]),
]

#: command -> (address, argument converter or None)
COMMANDS = {
    "mode": ("/l2d/mode", str),
    "figure": ("/l2d/figure", str),
    "lag": ("/l2d/lag", int),
    "seed": ("/l2d/seed", int),
    "meter": ("/l2d/meter", int),
    "tempo": ("/l2d/tempo", float),
    "accent": ("/l2d/accent", float),
    "pause": ("/l2d/pause", None),
    "resume": ("/l2d/resume", None),
    "stop": ("/l2d/stop", None),
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="osc_control.py",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--host", default="127.0.0.1", help="show's control host (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=9010, help="show's control UDP port (default 9010)")
    p.add_argument(
        "--listen-port",
        type=int,
        default=9000,
        help="port of the show's /l2d output for `listen` (default 9000)",
    )
    p.add_argument(
        "--seconds", type=float, default=30.0, help="how long `listen` runs (default 30 s)"
    )
    p.add_argument(
        "command",
        choices=[*COMMANDS, "cues", "listen"],
        help="what to send (see above)",
    )
    p.add_argument("value", nargs="?", help="the command's argument (mode, figure, number)")
    return p


def send(host: str, port: int, address: str, args: list) -> None:
    """Send one OSC message (python-osc) and say what went out."""
    from pythonosc.udp_client import SimpleUDPClient

    SimpleUDPClient(host, port).send_message(address, args)
    print(f"-> {host}:{port} {address} {' '.join(map(str, args))}".rstrip())


def listen(port: int, seconds: float) -> None:
    """Print the show's bar, tempo and skeleton messages for ``seconds``."""
    from pythonosc.dispatcher import Dispatcher
    from pythonosc.osc_server import ThreadingOSCUDPServer

    d = Dispatcher()
    d.map("/l2d/bar", lambda a, *v: print(f"{a} bar {v[0]} t={v[1]:.2f}s figure {v[2]}"))
    d.map("/l2d/tempo", lambda a, *v: print(f"{a} {v[0]:.1f} BPM"))
    d.map("/l2d/skeleton", lambda a, *v: print(f"{a} {v[0]} joints"))
    srv = ThreadingOSCUDPServer(("127.0.0.1", port), d)
    srv.timeout = 0.2
    print(f"listening on 127.0.0.1:{port} for {seconds:g} s (Ctrl-C to stop)")
    t_end = time.monotonic() + seconds
    try:
        while time.monotonic() < t_end:
            srv.handle_request()
    except KeyboardInterrupt:
        pass
    finally:
        srv.server_close()


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    if a.command == "listen":
        listen(a.listen_port, a.seconds)
        return 0
    if a.command == "cues":
        t0 = time.monotonic()
        for t, address, args in CUES:
            time.sleep(max(0.0, t0 + t - time.monotonic()))
            send(a.host, a.port, address, args)
        return 0
    address, conv = COMMANDS[a.command]
    if conv is None:
        args: list = []
    elif a.value is None:
        print(f"{a.command} needs a value, e.g. osc_control.py {a.command} ...", file=sys.stderr)
        return 2
    else:
        try:
            args = [conv(a.value)]
        except ValueError:
            print(f"{a.command}: bad value {a.value!r}", file=sys.stderr)
            return 2
    send(a.host, a.port, address, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
