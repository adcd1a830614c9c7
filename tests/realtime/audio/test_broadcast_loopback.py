"""Real-device test of broadcast mode (``l2d live --play --delay-bars L``): a click track
played through the PulseAudio null sink, delayed, and the OSC pose frames arrive within
one frame of the clicks being heard (``tests/benchmarks/eval_broadcast_sync.py`` does
the measurement; CI: ``.ci/test`` loads ``l2d_null``)."""

from __future__ import annotations

import pytest

from tests.support.pulse import pulse_ready

pytestmark = [pytest.mark.audio, pytest.mark.osc, pytest.mark.slow]


def test_delayed_sound_and_poses_within_one_frame(tmp_path):
    why = pulse_ready()
    if why:
        pytest.skip(why)
    from learn2dance.realtime.cli.main import main
    from tests.benchmarks.eval_broadcast_sync import measure

    corpus, model = tmp_path / "corpus", tmp_path / "model"
    assert main(["corpus", "demo", str(corpus), "--pieces", "2"]) == 0
    fast = ["--iter", "3", "--states", "3", "--mix", "1", "--k-max", "4"]
    assert main(["train", str(corpus), "-o", str(model), *fast]) == 0
    r = measure(str(model), delay_bars=1, seconds=10.0)
    assert r["clicks_matched"] >= 12, r
    assert r["source"]["output_underflows"] == 0
    assert r["broadcast"]["delay_s"] > 1.0 and r["source"]["output_delay_s"] == pytest.approx(
        r["broadcast"]["delay_s"], abs=1e-3
    )
    frame_ms = r["frame_ms"]
    assert abs(r["sync_error_ms"]["median"]) <= frame_ms, r
    assert r["within_one_frame"] >= 0.8, r
