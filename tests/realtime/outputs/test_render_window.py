"""The glfw window backend and the avatar sink, under X (an Xvfb started here when no
DISPLAY is set and Xvfb is installed; skipped cleanly otherwise)."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo, PoseFrame, ShowInfo
from tests.support.render import dance_pose, humanoid_skeleton

glfw = pytest.importorskip("glfw")
pytest.importorskip("moderngl")


def _die_with_parent() -> None:
    """Linux: SIGTERM the Xvfb child if this test process dies (no orphan servers)."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


@pytest.fixture(scope="module")
def display():
    if os.environ.get("DISPLAY"):
        yield os.environ["DISPLAY"]
        return
    xvfb = shutil.which("Xvfb")
    if xvfb is None:
        pytest.skip("no DISPLAY and no Xvfb")
    num = next((n for n in range(90, 140) if not Path(f"/tmp/.X11-unix/X{n}").exists()), None)
    if num is None:
        pytest.skip("no free X display number")
    proc = subprocess.Popen(
        [xvfb, f":{num}", "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        preexec_fn=_die_with_parent,
    )
    sock = Path(f"/tmp/.X11-unix/X{num}")
    for _ in range(100):
        if sock.exists():
            break
        time.sleep(0.05)
    os.environ["DISPLAY"] = f":{num}"
    try:
        yield os.environ["DISPLAY"]
    finally:
        del os.environ["DISPLAY"]
        proc.terminate()
        proc.wait(timeout=10)


def _window(size=(320, 240)):
    from learn2dance.realtime.outputs.gl_backends import RenderError, WindowBackend

    try:
        return WindowBackend(size, title="l2d test", vsync=False)
    except RenderError as e:
        pytest.skip(f"glfw cannot create a GL 3.3 window here: {e}")


@pytest.mark.gl
def test_window_draws_resizes_and_handles_keys(display):
    win = _window()
    try:
        skel = humanoid_skeleton()
        r = win.renderer(skel)
        root, ang = dance_pose(skel, 0.3)
        r.set_pose(root, ang)
        win.poll()
        win.present(r)
        img = win.read()
        w, h = win.size
        assert img.shape == (h, w, 3) and img.std() > 10
        # resizable: the framebuffer follows the window
        glfw.set_window_size(win.window, 400, 300)
        for _ in range(20):
            win.poll()
            if win.size == (400, 300):
                break
            time.sleep(0.02)
        win.present(r)
        assert win.read().shape[:2] == (win.size[1], win.size[0])
        # keys: Space pauses, F toggles fullscreen and back, Q quits; wheel zooms
        press = glfw.PRESS
        win._on_key(win.window, glfw.KEY_SPACE, 0, press, 0)
        assert win.paused
        win._on_key(win.window, glfw.KEY_SPACE, 0, press, 0)
        assert not win.paused
        z = r.camera.zoom
        win._on_scroll(win.window, 0, 2)
        assert r.camera.zoom < z
        yaw = r.camera.yaw_deg
        win._on_button(win.window, glfw.MOUSE_BUTTON_LEFT, press, 0)
        win._drag = (10.0, 10.0)
        win._on_cursor(win.window, 60.0, 10.0)
        assert r.camera.yaw_deg != yaw
        win._on_key(win.window, glfw.KEY_F, 0, press, 0)
        win._on_key(win.window, glfw.KEY_F, 0, press, 0)
        assert not win.fullscreen
        assert not win.should_close
        win._on_key(win.window, glfw.KEY_Q, 0, press, 0)
        assert win.should_close
        r.release()
    finally:
        win.close()


@pytest.mark.gl
def test_avatar_sink_threaded_with_recording(display, tmp_path):
    from learn2dance.realtime.outputs.avatar_sink import AvatarSink
    from learn2dance.realtime.outputs.video import probe

    skel = humanoid_skeleton()
    out = tmp_path / "live.mp4"
    sink = AvatarSink((320, 240), vsync=False, record=str(out), record_fps=30.0)
    sink.start(ShowInfo(skeleton=skel, fps=60.0, labels=["A"], meter=3))
    sink.on_bar(BarInfo(index=0, t=0.0, duration_s=2.0, label="A", next_label="A"))
    took = []
    for i in range(40):
        root, ang = dance_pose(skel, i / 60)
        sink.on_beat(BeatInfo(index=i, t=i / 60, position=i % 3 + 1, tempo_bpm=90.0))
        a = time.perf_counter()
        sink.on_frame(PoseFrame(index=i, t=i / 60, root_pos=root, angles=ang))
        took.append(time.perf_counter() - a)
        time.sleep(0.01)
    sink.close()
    st = sink.stats()
    assert st["avatar_error"] is None
    assert st["avatar_frames_in"] == 40 and st["avatar_frames_shown"] > 0
    # on_frame only hands the pose over (a render at this size takes milliseconds)
    assert np.median(took) < 0.001 and max(took) < 0.2
    # the recording follows audio time at record_fps: the last pose is at 39/60 s, so at
    # most floor(0.65 * 30) + 1 = 20 frames, however fast the window drew
    assert 5 <= st["avatar_frames_recorded"] <= 20
    assert probe(out)["frames"] == st["avatar_frames_recorded"]
    assert np.isfinite(st["avatar_frames_shown"])


@pytest.mark.gl
def test_avatar_sink_redraws_only_on_change_and_at_most_max_fps(display):
    """Without blocking vsync (Xvfb) the render thread must not spin: it draws when a pose
    arrives, at most max_fps a second, and (nearly) never while nothing changes."""
    from learn2dance.realtime.outputs.avatar_sink import AvatarSink

    skel = humanoid_skeleton()
    sink = AvatarSink((160, 120), vsync=False, samples=0, max_fps=20.0, idle_redraw_s=10.0)
    sink.start(ShowInfo(skeleton=skel, fps=60.0, labels=["A"], meter=3))
    try:
        root, ang = dance_pose(skel, 0.0)
        sink.on_frame(PoseFrame(index=0, t=0.0, root_pos=root, angles=ang))
        time.sleep(0.3)
        idle0 = sink.frames_shown
        time.sleep(0.6)  # nothing new: no redraw
        assert sink.frames_shown == idle0 and 1 <= idle0 <= 3
        # poses at 200 Hz for 1 s: drawn at most ~20 times
        t0 = time.monotonic()
        i = 0
        while time.monotonic() - t0 < 1.0:
            i += 1
            root, ang = dance_pose(skel, i / 60)
            sink.on_frame(PoseFrame(index=i, t=i / 60, root_pos=root, angles=ang))
            time.sleep(0.005)
        drawn = sink.frames_shown - idle0
        assert 5 <= drawn <= 23, drawn
        # a camera move alone triggers a redraw
        time.sleep(0.2)
        n0 = sink.frames_shown
        sink._renderer.camera.orbit(10.0, 0.0)
        time.sleep(0.2)
        assert sink.frames_shown == n0 + 1
    finally:
        sink.close()
    assert sink.stats()["avatar_error"] is None


@pytest.mark.gl
def test_avatar_sink_draws_paced_frames_at_their_due_time(display):
    """Broadcast mode with a playing source: frames come ahead of their sound with a due
    time; the window holds each one and draws it then (within a frame of it),
    and a beat sent after a frame waits behind it."""
    from learn2dance.realtime.outputs.avatar_sink import AvatarSink

    skel = humanoid_skeleton()
    sink = AvatarSink((160, 120), vsync=False, samples=0, idle_redraw_s=10.0)
    assert sink.paces
    sink.start(ShowInfo(skeleton=skel, fps=60.0, labels=["A"], meter=3))
    try:
        t0 = time.monotonic() + 0.2
        for i in range(60):  # one second of frames, handed over 0.2 s ahead, in bursts
            root, ang = dance_pose(skel, i / 60)
            sink.on_frame(PoseFrame(index=i, t=i / 60, root_pos=root, angles=ang, due=t0 + i / 60))
            if i == 30:
                sink.on_beat(BeatInfo(index=0, t=0.5, position=1, tempo_bpm=120.0))
                assert sink._events == []  # behind the paced frames, not shown yet
        time.sleep(1.5)
        st = sink.stats()
    finally:
        sink.close()
    assert st["avatar_error"] is None
    assert st["avatar_frames_paced"] >= 30, st  # each drawn when due (the newest of a late few)
    shown = st["avatar_shown_after_due_ms"]  # on screen minus due (ms)
    assert abs(shown["median"]) < 1000 / 120, st
    assert shown["p90_abs"] < 1000 / 60, st  # within a frame of its time
