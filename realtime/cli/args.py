"""Option types and checks shared by the ``l2d`` subcommands.

Light on purpose (argparse, os, pathlib only): every command module imports it at
registration time.

- :func:`add_command`: one ``l2d`` subcommand's parser (its module docstring as the
  description, laid out as written);
- :func:`seed_type`: the ``type=`` of every ``--seed`` option (0 .. 2**32 - 1, the
  range numpy and scikit-learn accept);
- :func:`finite_float` / :func:`int_range`: ``type=`` factories for numeric options with
  a range (``finite_float(min=0)`` refuses ``nan``, ``inf`` and negatives at parse time,
  naming the option and the allowed range);
- :func:`check_output_args` (:func:`~learn2dance.realtime.paths.check_output_path` on
  each named option): called while a command validates its arguments, before
  the long work starts, so that an output that cannot be written is one clear
  :class:`~.errors.ParameterError` instead of a traceback (or a lost result) at the end.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from typing import Literal

from learn2dance.realtime.paths import check_output_path

#: largest ``--seed`` (numpy's SeedSequence and scikit-learn take 32-bit seeds)
SEED_MAX = 2**32 - 1


def add_command(
    sub: argparse._SubParsersAction, name: str, *, help: str, description: str
) -> argparse.ArgumentParser:
    """Register subcommand ``name``: ``help`` is its line in ``l2d --help``, ``description``
    the text of ``l2d NAME --help`` (kept as written: paragraphs, lists, commands)."""
    return sub.add_parser(
        name,
        help=help,
        description=description,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


def seed_type(s: str) -> int:
    """argparse ``type`` of ``--seed``: an integer in 0 .. 2**32 - 1."""
    try:
        v = int(s)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(
            f"expected an integer in 0..{SEED_MAX} (2**32 - 1), got {s!r}"
        ) from None
    if not 0 <= v <= SEED_MAX:
        raise argparse.ArgumentTypeError(
            f"must be an integer in 0..{SEED_MAX} (2**32 - 1), got {v}"
        )
    return v


def _range_text(
    lo: float | None, hi: float | None, lo_open: bool = False, hi_open: bool = False
) -> str:
    """``">= 0"``, ``"> 0"``, ``"<= 1"`` or ``"in [0, 1)"`` (empty: no bound)."""
    if lo is not None and hi is not None:
        return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"{'<' if hi_open else '<='} {hi:g}"
    return ""


def finite_float(
    min: float | None = None,
    max: float | None = None,
    *,
    min_open: bool = False,
    max_open: bool = False,
) -> Callable[[str], float]:
    """argparse ``type`` factory: a finite float (no nan / inf) in the given range.

    ``min`` / ``max``: inclusive bounds (``None``: unbounded); ``min_open`` /
    ``max_open`` make them exclusive, e.g. ``finite_float(0, 1, max_open=True)`` is
    ``0 <= x < 1`` and ``finite_float(0, min_open=True)`` is ``x > 0``. The error names
    the range; argparse prefixes it with the option (``argument --delta: ...``).
    """
    rng = _range_text(min, max, min_open, max_open)
    want = "a finite number" + (f" {rng}" if rng else "")

    def parse(s: str) -> float:
        try:
            v = float(s)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"must be {want}, got {s!r}") from None
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"must be {want}, got {s!r}")
        low_bad = min is not None and (v <= min if min_open else v < min)
        high_bad = max is not None and (v >= max if max_open else v > max)
        if low_bad or high_bad:
            raise argparse.ArgumentTypeError(f"must be {rng}, got {v:g}")
        return v

    parse.__name__ = "finite_float"
    return parse


def int_range(min: int | None = None, max: int | None = None) -> Callable[[str], int]:
    """argparse ``type`` factory: an integer in ``min .. max`` (inclusive; ``None``:
    unbounded); the error names the range."""
    rng = _range_text(min, max)
    want = "an integer" + (f" {rng}" if rng else "")

    def parse(s: str) -> int:
        try:
            v = int(s)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"must be {want}, got {s!r}") from None
        if (min is not None and v < min) or (max is not None and v > max):
            raise argparse.ArgumentTypeError(f"must be {want}, got {v}")
        return v

    parse.__name__ = "int_range"
    return parse


def check_output_args(args: argparse.Namespace, **kinds: Literal["file", "dir"]) -> None:
    """:func:`check_output_path` on each named option of ``args`` that is set, e.g.
    ``check_output_args(args, json="file", plots="dir")`` checks ``--json`` and ``--plots``."""
    for dest, kind in kinds.items():
        v = getattr(args, dest, None)
        if v:
            check_output_path(v, kind=kind, option="--" + dest.replace("_", "-"))
