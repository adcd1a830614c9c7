"""The `l2d` command line: `main` wires the commands, `args` holds the shared argument
types; one module per live-side command (demo, beats, live, render). The offline
commands live in `learn2dance.offline.cli` and arrive through the `learn2dance.commands`
entry points.
"""
