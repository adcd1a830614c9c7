"""The show runs without the training stack (the base install, ``pip install learn2dance``).

``l2d live`` runs in a subprocess whose import system refuses hmmlearn, scikit-learn,
matplotlib, mir_eval, librosa and tqdm (a ``sys.meta_path`` blocker installed
before learn2dance is imported), on a model trained here with the full stack, and its
poses arrive over OSC on a UDP socket. Under the same blocker ``l2d train`` exits 1 with
one line naming the extra to install, no traceback. (The real check, a fresh venv with
``pip install .`` and no extras, is recorded in the closing note of the issue.)
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from tests.support.corpora import FAST, chord_corpus

#: the training / evaluation stack (import names) a show machine does not install
BLOCKED = ("hmmlearn", "sklearn", "matplotlib", "mir_eval", "librosa", "tqdm")

BOOT = f"""
import sys
BLOCKED = {set(BLOCKED)!r}
class _Blocker:
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}} (blocked)", name=name)
        return None
sys.meta_path.insert(0, _Blocker())
from learn2dance.realtime.cli.main import main
sys.exit(main(sys.argv[1:]))
"""


def run_blocked(*argv: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """``l2d ARGV`` in a fresh interpreter that cannot import :data:`BLOCKED`."""
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    env.pop("DISPLAY", None)
    return subprocess.run(
        [sys.executable, "-c", BOOT, *argv],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=Path(__file__).resolve().parents[2],
    )


@pytest.fixture(scope="module")
def show_model(tmp_path_factory) -> tuple[Path, Path]:
    """A small model with figure models (trained with the full stack, in this process),
    and a song from its corpus."""
    from learn2dance.realtime.cli.main import main

    root = tmp_path_factory.mktemp("show")
    corpus = chord_corpus(root / "corpus", [3, 3, 4, 4], motion=True)
    model = root / "model"
    assert main(["train", str(corpus), "-o", str(model), "--seed", "0", *FAST]) == 0
    return model, corpus / "pieces" / "p0" / "audio.wav"


class _Receiver:
    """A UDP socket on 127.0.0.1 collecting OSC addresses in a thread."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.packets: list[bytes] = []
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._loop, daemon=True)
        self._th.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.packets.append(self.sock.recvfrom(65536)[0])
            except TimeoutError:
                continue
            except OSError:
                return

    def close(self) -> list[str]:
        from pythonosc.osc_packet import OscPacket

        self._stop.set()
        self._th.join(timeout=2.0)
        self.sock.close()
        return [m.message.address for p in self.packets for m in OscPacket(p).messages]


@pytest.mark.osc
def test_live_show_runs_without_the_training_stack(show_model):
    model, song = show_model
    rx = _Receiver()
    try:
        r = run_blocked(
            "live", str(model), "--input", str(song), "--speed", "0", "--headless",
            "--osc", f"127.0.0.1:{rx.port}", "--seed", "0",
        )  # fmt: skip
    finally:
        addresses = rx.close()
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Traceback" not in r.stderr
    n_pose = addresses.count("/l2d/pose")
    # the song is 6.25 s: 374 frames at 60 Hz (UDP on loopback may drop a few)
    assert n_pose >= 300, f"{n_pose} /l2d/pose messages arrived ({len(addresses)} in all)"
    assert "/l2d/bar" in addresses and "/l2d/beat" in addresses


def test_train_names_the_extra_without_a_traceback(show_model, tmp_path):
    model, song = show_model
    corpus = song.parents[2]
    r = run_blocked("train", str(corpus), "-o", str(tmp_path / "m"), *FAST)
    assert r.returncode == 1, r.stderr[-3000:]
    assert 'pip install "learn2dance[train]"' in r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "m").exists()
    r = run_blocked("eval", str(corpus), "--model", str(model), "--json", str(tmp_path / "e.json"))
    assert r.returncode == 1 and 'pip install "learn2dance[eval]"' in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_require_extra_messages():
    from learn2dance.realtime import extras
    from learn2dance.realtime.errors import L2DError

    extras.require_extra("train", "numpy")  # installed: nothing happens
    with pytest.raises(L2DError) as e:
        extras.require_extra("train", "numpy", "no_such_module_l2d")
    assert str(e.value) == (
        'this command needs the "train" extra: pip install "learn2dance[train]" '
        "(missing: no_such_module_l2d)"
    )
    err = extras.extra_for_missing(ModuleNotFoundError("x", name="matplotlib.pyplot"))
    assert err is not None and err.extra == "eval"
    assert extras.extra_for_missing(ModuleNotFoundError("x", name="numpy")) is None
