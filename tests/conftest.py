"""Shared fixtures. Tests that need ../shared/data use the ``shared_data`` fixture, which
skips with a clear reason when the directory is absent (a user's clone has no data)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

# training code sets its own thread limits; keep tests deterministic and light on 2 cores
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("L2D_SHARED_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(
            f"shared data not found at {SHARED_DATA} (set L2D_SHARED_DATA); licences forbid shipping it"
        )
    return SHARED_DATA


#: size of the session's small demo corpus (the default `l2d corpus demo` has 16 pieces)
DEMO_CORPUS_PIECES = 8
DEMO_CORPUS_SEED = 0


@pytest.fixture(scope="session")
def demo_corpus_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small procedural demo corpus (8 pieces, seed 0, 22050 Hz: about 13 min of audio
    and motion), generated once per test session (~4 s). Treat it as read-only."""
    from learn2dance.offline.corpus.demo import generate_demo_corpus

    out = tmp_path_factory.mktemp("demo_corpus") / "corpus"
    return generate_demo_corpus(out, seed=DEMO_CORPUS_SEED, n_pieces=DEMO_CORPUS_PIECES)


@pytest.fixture(autouse=True)
def _capsules_after_each_test():
    """``l2d live / render / demo --avatar`` set the show's body for the process; put the
    renderer's default (capsules) back after every test."""
    yield
    from learn2dance.realtime.outputs import avatar_choice

    avatar_choice.set_avatar("capsules")
