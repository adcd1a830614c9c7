"""The ``l2d`` command line.

Each subcommand lives in its own module that defines ``register(subparsers)``; this
file only wires them together, so importing it is cheap (heavy libraries are imported
inside each command's ``run`` function). Add a command by adding its module to
:data:`REALTIME_COMMANDS` (or, for another package, to the
:data:`ENTRY_POINT_GROUP` entry points).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from learn2dance.realtime.errors import L2DError

#: the live side's own commands (modules that define ``register(subparsers)``)
REALTIME_COMMANDS = {
    "demo": "learn2dance.realtime.cli.demo",
    "beats": "learn2dance.realtime.cli.beats",
    "live": "learn2dance.realtime.cli.live",
    "render": "learn2dance.realtime.cli.render",
}
#: entry-point group through which other packages add commands: ``learn2dance.offline``
#: declares ``corpus``, ``train``, ``eval`` and ``synth`` there (pyproject.toml), so this
#: package finds them without importing the training side
ENTRY_POINT_GROUP = "learn2dance.commands"
#: the order of ``l2d --help``; commands not named here follow, sorted
HELP_ORDER = ("demo", "corpus", "train", "eval", "synth", "beats", "live", "render")


def command_modules() -> dict[str, str]:
    """Command name -> module path, in ``l2d --help`` order: this package's commands and
    those installed under the :data:`ENTRY_POINT_GROUP` entry points."""
    from importlib.metadata import entry_points

    found = dict(REALTIME_COMMANDS)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep.value.split(":")[0])
    order = [n for n in HELP_ORDER if n in found] + sorted(set(found) - set(HELP_ORDER))
    return {n: found[n] for n in order}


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
    from learn2dance.realtime import __version__

    parser = argparse.ArgumentParser(
        prog="l2d", description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--version", action="version", version=f"learn2dance {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for modname in command_modules().values():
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
    except ModuleNotFoundError as e:  # an optional extra's module that no command asked for
        from learn2dance.realtime.extras import extra_for_missing

        if (err := extra_for_missing(e)) is None:
            raise
        print(f"l2d {args.command}: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
