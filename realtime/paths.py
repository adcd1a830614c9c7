"""Paths the commands write and read: output checks before long work starts, and the
paths stored in files the tools write (an ``l2d synth`` OUT.json).

Light on purpose (os and pathlib only): the command line and the outputs both use it.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path
from typing import Literal

from learn2dance.realtime.errors import ParameterError


def _has_suffix(p: Path, suffixes: Iterable[str]) -> bool:
    name = p.name.lower()
    return any(name.endswith(s.lower()) for s in suffixes)


def check_output_path(
    path: str | Path,
    *,
    kind: Literal["file", "dir"] = "file",
    option: str | None = None,
    suffixes: Iterable[str] | None = None,
) -> Path:
    """Check, without writing anything, that ``path`` can be written; return it as a Path.

    kind : ``"file"``: a file to (over)write: ``path`` must not be a directory;
        ``"dir"``: a directory to create or write into: ``path`` must not be a file.
    option : how the command line names the path (e.g. ``"--json"``), for the message
    suffixes : allowed file name endings (e.g. ``(".mp4", ".mkv")``), case-insensitive

    The missing parent directories must be creatable: the nearest existing ancestor must
    be a writable directory. Raises :class:`ParameterError` (one line, naming the option
    and the path) otherwise.
    """
    p = Path(path)
    what = f"{option} {p}" if option else str(p)
    if str(path) == "":
        raise ParameterError(f"{option or 'output path'}: empty path")
    if suffixes is not None:
        suffixes = tuple(suffixes)
        if not _has_suffix(p, suffixes):
            raise ParameterError(f"{what}: unsupported file type; use {', '.join(suffixes)}")
    if kind == "file":
        if p.is_dir():
            raise ParameterError(f"{what}: is a directory (expected a file name)")
        if p.exists() and not os.access(p, os.W_OK):
            raise ParameterError(f"{what}: file exists and is not writable")
    elif kind == "dir":
        if p.exists() and not p.is_dir():
            raise ParameterError(f"{what}: exists and is not a directory")
        if p.is_dir():
            if not os.access(p, os.W_OK | os.X_OK):
                raise ParameterError(f"{what}: directory is not writable")
            return p
    else:
        raise ParameterError(f"check_output_path: kind must be 'file' or 'dir', got {kind!r}")
    _check_creatable(p, what)
    return p


def _check_creatable(p: Path, what: str) -> None:
    """The nearest existing ancestor of ``p`` must be a writable directory (the rest is
    created); ``what`` names the path in the message."""
    for a in p.absolute().parents:
        if not a.exists():
            if a.is_symlink():
                raise ParameterError(f"{what}: {a} is a broken symbolic link")
            continue
        if not a.is_dir():
            raise ParameterError(f"{what}: {a} is not a directory")
        if not os.access(a, os.W_OK | os.X_OK):
            raise ParameterError(f"{what}: directory {a} is not writable")
        break


def resolve_synth_path(json_path: str | Path, value: str) -> Path | None:
    """Find a path stored in an ``l2d synth`` OUT.json (its "audio" / "model" field): an
    absolute path, else relative to the JSON's directory (files written since the paths
    are stored that way), else relative to the current directory (older files stored
    them as given on the command line). None when it exists nowhere."""
    p = Path(value)
    if p.is_absolute():
        return p if p.exists() else None
    for cand in (Path(json_path).parent / p, p):
        if cand.exists():
            return cand
    return None
