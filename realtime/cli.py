"""The ``l2d`` command line.

Each subcommand lives in its own module that defines ``register(subparsers)``; this
file only wires them together, so importing it is cheap (heavy libraries are imported
inside each command's ``run`` function). Add a command by adding its module to
:data:`COMMANDS`.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .errors import L2DError

#: modules that define ``register(subparsers)``, in the order shown by ``l2d --help``
COMMANDS = [
    "learn2dance.realtime.cmd_demo",
    "learn2dance.offline.cmd_corpus",
    "learn2dance.offline.cmd_train",
    "learn2dance.offline.cmd_eval",
    "learn2dance.offline.cmd_synth",
    "learn2dance.realtime.cmd_beats",
    "learn2dance.realtime.cmd_live",
    "learn2dance.realtime.cmd_render",
]

DESCRIPTION = """\
learn2dance: music in, a dancing avatar out.

Offline: build or import a dance corpus, train the four models of Learn2Dance
(Ofli et al. 2012), synthesize and evaluate choreographies. Live: track beats and
bars in audio from a sound card or a file, decide a figure per bar, and stream
poses to the built-in avatar and over OSC / VMC.

Start with `l2d demo`, or `l2d corpus demo corpus-demo` then `l2d train corpus-demo -o model`.
Every subcommand has its own --help.
"""


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="l2d", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"learn2dance {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for modname in COMMANDS:
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as e:
            if e.name == modname:  # command not built (yet) in this checkout
                continue
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        rc = args.func(args)
    except L2DError as e:
        print(f"l2d {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
