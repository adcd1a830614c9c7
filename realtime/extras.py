"""Optional dependency groups ("extras") and the error a command gives when one is missing.

The base install (``pip install learn2dance``) is the show: ``l2d live``, ``l2d render``,
``l2d beats``, ``l2d synth``, ``l2d corpus demo|bvh|check``. The training stack comes with
extras (pyproject.toml)::

    pip install "learn2dance[train]"   # l2d train, l2d corpus ballroom
    pip install "learn2dance[eval]"    # l2d eval (+ --plots): train + matplotlib, mir_eval
    pip install "learn2dance[all]"     # every command + the test suite and linters

A command that needs an extra calls :func:`require_extra` first thing in its ``run``, so a
show machine gets one line naming what to install (exit 1, no traceback) instead of an
ImportError halfway through.
"""

from __future__ import annotations

import importlib.util

from learn2dance.realtime.errors import L2DError

#: import name -> the extra that installs it (``eval`` includes ``train``)
EXTRA_OF_MODULE = {
    "hmmlearn": "train",
    "sklearn": "train",
    "threadpoolctl": "train",
    "librosa": "train",
    "tqdm": "train",
    "matplotlib": "eval",
    "mir_eval": "eval",
}
#: the modules the training commands import (``l2d train``, the folds of ``l2d eval``)
TRAINING_MODULES = ("hmmlearn", "sklearn", "numba", "threadpoolctl")


class MissingExtraError(L2DError):
    """A command needs an optional dependency group that is not installed."""

    def __init__(self, extra: str, missing: list[str] | tuple[str, ...] = ()) -> None:
        self.extra = extra
        self.missing = tuple(missing)
        hint = f" (missing: {', '.join(self.missing)})" if self.missing else ""
        super().__init__(
            f'this command needs the "{extra}" extra: pip install "learn2dance[{extra}]"{hint}'
        )


def is_installed(module: str) -> bool:
    """Whether ``module`` can be imported (found on the path; not imported)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a parent package missing, or a broken finder
        return False


def require_extra(extra: str, *modules: str) -> None:
    """Raise :class:`MissingExtraError` naming ``extra`` if one of ``modules`` (import
    names; default: every module of that extra) is not installed."""
    wanted = modules or tuple(m for m, e in EXTRA_OF_MODULE.items() if e == extra)
    missing = [m for m in wanted if not is_installed(m)]
    if missing:
        raise MissingExtraError(extra, missing)


def extra_for_missing(exc: ModuleNotFoundError) -> MissingExtraError | None:
    """The :class:`MissingExtraError` for an import that failed because an extra is not
    installed (``exc.name`` is one of its modules), else None."""
    top = (exc.name or "").split(".")[0]
    extra = EXTRA_OF_MODULE.get(top)
    return MissingExtraError(extra, [top]) if extra else None
