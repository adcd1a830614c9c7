"""One exception family for learn2dance.

Every error a user can cause (a bad corpus file, a corrupt model, a bad option)
raises a subclass of :class:`L2DError` whose message names the file, the field
and what was expected. Validation uses ``raise``, never ``assert``.
"""

from __future__ import annotations

from pathlib import Path


class L2DError(Exception):
    """Base class of every error learn2dance raises on purpose."""


class ParameterError(L2DError, ValueError):
    """A function or command got an argument outside its documented range."""


class CorpusError(L2DError):
    """A corpus directory or one of its files is malformed.

    Parameters
    ----------
    path : file (or directory) at fault
    field : the JSON field / array name at fault, or None
    message : what is wrong and what was expected
    """

    def __init__(self, path: str | Path, field: str | None, message: str) -> None:
        self.path = str(path)
        self.field = field
        self.message = message
        where = f"{self.path}" + (f": field '{field}'" if field else "")
        super().__init__(f"{where}: {message}")


class ModelError(L2DError):
    """A model directory is missing, corrupt, or of another schema version."""

    def __init__(self, path: str | Path, message: str) -> None:
        self.path = str(path)
        super().__init__(f"{path}: {message}")


class AudioError(L2DError):
    """An audio file or device could not be opened or read."""
