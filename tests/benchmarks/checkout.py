"""Run another checkout's code (e.g. a worktree of ``main``) from this one's virtual
environment: a folder holding a ``learn2dance`` package of links to that checkout's
``realtime``, ``offline`` and ``shaders``, put first on ``PYTHONPATH``. The benchmarks'
``--code DIR`` option uses it to measure the "before" of a change with the same inputs."""

from __future__ import annotations

import os
from pathlib import Path


def code_env(code: Path | None, work: Path) -> dict[str, str]:
    """The environment for subprocesses: this one, single-threaded BLAS, and with
    ``code`` (a checkout) first on the import path when given."""
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    if code is None:
        return env
    pkg = Path(work).resolve() / "code" / "learn2dance"
    pkg.mkdir(parents=True, exist_ok=True)
    for d in ("realtime", "offline", "shaders"):
        link = pkg / d
        if link.is_symlink() or link.exists():
            link.unlink()
        link.symlink_to(Path(code).resolve() / d)
    env["PYTHONPATH"] = str(pkg.parent)
    return env
