"""Real-device test of the broadcast pass-through (``l2d live --input pulse --pass-through
--delay-bars 1``): a click track played into the null sink ``l2d_null`` is recorded by the
engine, passed through one full-duplex stream to a second null sink ``l2d_null2`` (loaded
here), heard there ``delay_s`` (and the input backlog) later, and the OSC pose frames,
each held by the output process until the DAC time of its sound, arrive within about a
frame of it (``tests/benchmarks/eval_passthrough_sync.py`` does the measurement; CI:
``.ci/test`` loads ``l2d_null``)."""

from __future__ import annotations

import pytest

from tests.support.pulse import SINK_B, load_null_sink, pulse_ready, unload_module

pytestmark = [pytest.mark.audio, pytest.mark.osc, pytest.mark.slow]


def test_passed_through_sound_and_poses_within_one_frame(tmp_path):
    why = pulse_ready()
    if why:
        pytest.skip(why)
    from learn2dance.realtime.cli.main import main
    from tests.benchmarks.eval_passthrough_sync import measure

    corpus, model = tmp_path / "corpus", tmp_path / "model"
    assert main(["corpus", "demo", str(corpus), "--pieces", "2"]) == 0
    fast = ["--iter", "3", "--states", "3", "--mix", "1", "--k-max", "4"]
    assert main(["train", str(corpus), "-o", str(model), *fast]) == 0
    module = load_null_sink(SINK_B)
    try:
        r = measure(str(model), delay_bars=1, seconds=10.0)
    finally:
        unload_module(module)
    assert r["clicks_matched"] >= 12, r
    pt = r["source"]["pass_through"]
    assert r["source"]["callback_errors"] == 0 and r["source"]["reconnects"] == 0, r
    assert pt["lead_s"] == pytest.approx(r["broadcast"]["delay_s"], abs=1e-3)
    # the ring's delay: the broadcast delay less the output lead PortAudio reports
    lead = pt["calibrated_output_ms"] or pt["output_latency_ms"]
    assert pt["delay_s"] == pytest.approx(pt["lead_s"] - lead / 1e3, abs=1e-3)
    # the sound's delay does not wander far (no start-up bursts replayed)
    assert r["sound_delay_spread_ms"] <= 20.0, r
    assert abs(r["sound_delay_s_median"] - pt["lead_s"]) <= 0.2, r
    # every frame paced by the DAC time of its sound, hardly any handed over too late
    out = r["outputs"]
    assert out["outputs_frames_paced"] > 0.5 * r["pose_frames_received"], out
    assert out["outputs_frames_late"] <= 0.05 * out["outputs_frames_paced"], out
    # within a frame in the median (frames sent when their block is read, not paced: ~-20
    # ms), 90 % of the clicks within two: these 10 s of clicks are heard in the stream's
    # first ~20 s, while the ALSA pulse plugin's DAC times settle (docs/live.md)
    frame_ms = r["frame_ms"]
    assert abs(r["sync_error_ms"]["median"]) <= frame_ms, r
    assert r["sync_error_ms"]["p90_abs"] <= 2 * frame_ms, r
