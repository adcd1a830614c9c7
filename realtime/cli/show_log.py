"""The show log of ``l2d live``: stdlib :mod:`logging`, ``-v`` / ``-q``, ``--log FILE``.

What is logged (``docs/live.md``, "Show log"): start-up (model, input device and rates,
outputs, clock), clock source changes, lost and regained beat lock, control commands
accepted and rejected (rate-limited by the engine), sink errors, progress every 5 s of
audio and the end-of-show summary.

**Never on the audio path.** Every record goes through a
:class:`logging.handlers.QueueHandler` (a put into an unbounded in-memory queue, no I/O)
to a :class:`~logging.handlers.QueueListener` thread that formats and writes it; the
audio callback itself logs nothing (it only copies into a ring buffer), and the engine
thread only enqueues.

Levels: stderr shows INFO and above (``-q``: errors only, ``-v``: DEBUG); the
``--log`` file gets INFO and above (DEBUG with ``-v``), with wall-clock time stamps.
"""

from __future__ import annotations

import argparse
import logging
import logging.handlers
import queue
import sys
from pathlib import Path

from learn2dance.realtime.errors import L2DError
from learn2dance.realtime.paths import check_output_path

#: the root logger of the package (the engine logs to ``learn2dance.engine``)
LOGGER = "learn2dance"

log = logging.getLogger("learn2dance.live")


def add_log_options(p: argparse.ArgumentParser) -> None:
    """``-v`` / ``--verbose`` and ``--log FILE`` (``-q`` / ``--quiet`` is the command's)."""
    p.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        help="log debug detail too (stderr and --log)",
    )
    p.add_argument(
        "--log",
        metavar="FILE",
        default=None,
        help="also write the show log to FILE (appended; time-stamped lines)",
    )


class ShowLog:
    """The logging set-up of one show: :meth:`close` flushes and restores it."""

    def __init__(self, *, verbose: bool, quiet: bool, path: str | None) -> None:
        self.root = logging.getLogger(LOGGER)
        self._saved = (self.root.level, list(self.root.handlers), self.root.propagate)
        term = logging.StreamHandler(sys.stderr)
        term.setLevel(logging.DEBUG if verbose else logging.ERROR if quiet else logging.INFO)
        term.setFormatter(logging.Formatter("[live] %(message)s"))
        handlers: list[logging.Handler] = [term]
        self.file: logging.FileHandler | None = None
        if path:
            check_output_path(path, kind="file", option="--log")
            try:
                Path(path).parent.mkdir(parents=True, exist_ok=True)
                self.file = logging.FileHandler(path, encoding="utf-8")
            except OSError as e:
                raise L2DError(f"--log {path}: cannot be written ({e})") from e
            self.file.setLevel(logging.DEBUG if verbose else logging.INFO)
            self.file.setFormatter(
                logging.Formatter("%(asctime)s %(levelname)-7s %(name)s: %(message)s")
            )
            handlers.append(self.file)
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.listener = logging.handlers.QueueListener(
            self.queue, *handlers, respect_handler_level=True
        )
        self.root.handlers = [logging.handlers.QueueHandler(self.queue)]
        self.root.setLevel(min(h.level for h in handlers))
        self.root.propagate = False
        self.listener.start()

    def close(self) -> None:
        """Write what is queued, close the file, restore the previous logging set-up."""
        self.listener.stop()
        if self.file is not None:
            self.file.close()
        level, handlers, propagate = self._saved
        self.root.setLevel(level)
        self.root.handlers = handlers
        self.root.propagate = propagate


def start_logging(args: argparse.Namespace) -> ShowLog:
    """The show log of ``l2d live``'s options (``--verbose``, ``--quiet``, ``--log``)."""
    return ShowLog(verbose=bool(args.verbose), quiet=bool(args.quiet), path=args.log)
