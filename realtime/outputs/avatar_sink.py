"""The avatar window as a live-engine sink (:class:`AvatarSink`), optionally recorded."""

from __future__ import annotations

import threading
import time

import numpy as np

from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo, PoseFrame, ShowInfo, Sink
from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.outputs.gl_backends import WindowBackend
from learn2dance.realtime.outputs.output_process import Pacer
from learn2dance.realtime.outputs.renderer import Renderer, RenderError


def _fit(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Crop / pad (black) an (H, W, 3) image to ``size`` = (W, H), anchored top-left (a
    window resized while recording keeps the recording's size)."""
    w, h = size
    out = np.zeros((h, w, 3), np.uint8)
    hh, ww = min(h, img.shape[0]), min(w, img.shape[1])
    out[:hh, :ww] = img[:hh, :ww]
    return out


#: paced frames the window holds at most (0.1 s ahead at 60 fps is 6); more: a render
#: thread far behind, whose held frames are dropped
PACED_QUEUE = 1024
#: how many paced frames' lateness the stats keep (the newest)
LATE_RING = 4096


class AvatarSink(Sink):
    """The avatar window as a live-engine sink.

    The window lives in its own render thread (it owns the GL context): ``on_frame`` only
    stores the newest frame, so the engine never waits for vsync or the GPU. The thread
    polls input about every 5 ms but **draws only when something changed** (a new pose,
    a beat/bar event, the camera, the window size, pause or HUD toggles; and at least
    every ``idle_redraw_s``), and at most ``max_fps`` times a second, so it does not spin
    when vsync does not block (Xvfb, software GL) and leaves the CPU to the engine. With
    ``record`` it writes each shown frame to a video through :class:`~.video.VideoWriter`
    (``l2d live --record``).

    **Paced** (threaded): a frame with a ``due`` time (broadcast mode with a source that
    plays the sound) waits, with the beat and bar events that came before it, until that
    time on the monotonic clock (the output process's :class:`~.output_process.Pacer`,
    bounded here); the render thread wakes for it and
    draws it then, starting as long before as a draw takes (a moving average, at most
    a frame), so that it is on screen at its time (``avatar_shown_after_due_ms`` in the
    stats: when each was shown relative to its time, negative when early).

    Parameters
    ----------
    size : window size in pixels
    fullscreen, vsync : window options
    record : optional .mp4 path, written at ``record_fps`` frames per second of audio
        time (default 30; x264 "ultrafast", encoded in its own thread)
    record_audio : audio file muxed into the recording at close (file replay: the input;
        video time 0 = audio time 0)
    samples : MSAA samples of the window (4; 0 is faster on a CPU renderer)
    threaded : False draws inside ``on_frame`` instead (for tests / single-thread use)
    max_fps : redraw cap in frames per second (default: the show's pose rate, at most 120)
    idle_redraw_s : redraw at least this often when nothing changed (seconds, default 0.5)
    """

    name = "avatar"

    def __init__(
        self,
        size: tuple[int, int] = (1280, 720),
        *,
        fullscreen: bool = False,
        vsync: bool = True,
        record: str | None = None,
        record_fps: float | None = None,
        record_audio: str | None = None,
        samples: int = 4,
        threaded: bool = True,
        visible: bool = True,
        max_fps: float | None = None,
        idle_redraw_s: float = 0.5,
    ) -> None:
        if max_fps is not None and not max_fps > 0:
            raise ParameterError(f"AvatarSink max_fps must be > 0, got {max_fps}")
        self.max_fps, self.idle_redraw_s = max_fps, float(idle_redraw_s)
        self._dirty = True
        self._view_key: tuple | None = None
        self.size, self.fullscreen, self.vsync = size, fullscreen, vsync
        self.record, self.record_fps, self.record_audio = record, record_fps, record_audio
        self.threaded, self.visible, self.samples = threaded, visible, samples
        self._latest: PoseFrame | None = None
        self._events: list = []
        #: frames and events waiting for their due time, in order (threaded)
        self._pacer = Pacer()
        self._late_ms = np.zeros(LATE_RING)  # how late paced frames were drawn (ring)
        self._n_late = 0
        self._drawing_due = 0.0  # the due time of the frame being drawn (0: unpaced)
        self._draw_s = 0.0  # how long a draw takes (moving average, at most a frame)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self.frames_in = 0
        self.frames_shown = 0
        self.frames_recorded = 0
        self.quit_requested = False
        self._backend: WindowBackend | None = None
        self._renderer: Renderer | None = None
        self._writer = None
        self._rec_k = 0
        self._info: ShowInfo | None = None

    def start(self, info: ShowInfo) -> None:
        self._info = info
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name="l2d-avatar", daemon=True)
            self._thread.start()
            self._ready.wait(timeout=20.0)
            if self._error is not None:
                raise RenderError(f"avatar window failed: {self._error}") from self._error
        else:
            self._open()

    def _open(self) -> None:
        info = self._info
        self._backend = WindowBackend(
            self.size,
            title=info.title,
            vsync=self.vsync,
            fullscreen=self.fullscreen,
            visible=self.visible,
            samples=self.samples,
        )
        from learn2dance.realtime.outputs.avatar_choice import current_avatar

        self._renderer = self._backend.renderer(info.skeleton, avatar=current_avatar())
        self._renderer.hud.title = info.title
        self._renderer.hud.meter = info.meter
        if self.record:
            from learn2dance.realtime.outputs.video import AsyncWriter, VideoWriter

            w, h = self._backend.size
            w, h = w - w % 2, h - h % 2
            self._writer = AsyncWriter(
                VideoWriter(
                    self.record,
                    (w, h),
                    fps=self.record_fps or 30.0,
                    audio=self.record_audio,
                    preset="ultrafast",
                )
            )

    @property
    def paces(self) -> bool:  # type: ignore[override]
        """The render thread presents each frame at its due time (not inline drawing)."""
        return self.threaded

    def _release(self, now: float) -> tuple[bool, float | None]:
        """Move the paced frames due by ``now`` (the newest becomes the one to draw) and
        the events before the next one out of the queue. Returns (a frame was released,
        the next paced frame's due time or None)."""
        released = False
        with self._lock:
            for item in self._pacer.due(now):
                if isinstance(item, PoseFrame):
                    self._latest, released = item, True
                else:
                    self._events.append(item)
            del self._events[:-64]
            return released, self._pacer.next_due()

    def _drain(self) -> None:
        with self._lock:
            events, self._events = self._events, []
            frame = self._latest
            self._latest = None
        self._drawing_due = frame.due if frame is not None else 0.0
        r = self._renderer
        for ev in events:
            if isinstance(ev, BeatInfo):
                r.hud.on_beat(ev)
            elif isinstance(ev, BarInfo):
                r.hud.on_bar(ev)
        if frame is not None and not self._backend.paused:
            r.on_frame(frame)

    def _view_state(self) -> tuple:
        """What, besides new poses and events, changes the picture."""
        b, r = self._backend, self._renderer
        c = r.camera
        tgt = None if c.target is None else tuple(np.round(np.asarray(c.target), 6))
        return (
            c.yaw_deg,
            c.pitch_deg,
            c.zoom,
            tgt is None,
            tuple(b.size),
            b.paused,
            r.hud.visible,
            b.fullscreen,
        )

    def _show(self) -> None:
        b = self._backend
        b.poll()
        self._drain()
        self._present()

    def _present(self) -> None:
        b = self._backend
        b.present(self._renderer)
        self.frames_shown += 1
        if self._drawing_due > 0:
            self._late_ms[self._n_late % LATE_RING] = (time.monotonic() - self._drawing_due) * 1e3
            self._n_late += 1
            self._drawing_due = 0.0
        if self._writer is not None and not b.paused and self._renderer.frames_drawn > 0:
            # video frame k shows audio time k / fps: write every frame due by the newest
            # pose's time (repeating this image when the display runs slower than fps)
            due = int(np.floor(self._renderer.hud.t * self._writer.fps + 1e-6)) + 1
            if due > self._rec_k:
                img = b.read()
                if img.shape[:2] != (self._writer.size[1], self._writer.size[0]):
                    img = _fit(img, self._writer.size)
                else:
                    img = img.copy()  # the encoder thread keeps it
                while self._rec_k < due:
                    self._writer.write(img)
                    self._rec_k += 1
                    self.frames_recorded += 1
        if b.should_close:
            self.quit_requested = True

    def _run(self) -> None:
        try:
            self._open()
        except BaseException as e:  # reported to start()
            self._error = e
            self._ready.set()
            return
        self._ready.set()
        fps = self.max_fps or min(120.0, float(self._info.fps or 60.0))
        period = 1.0 / fps
        last = -1e9
        try:
            while not self._stop.is_set():
                b = self._backend
                b.poll()
                if b.should_close:
                    self.quit_requested = True
                key = self._view_state()
                now = time.monotonic()
                # a frame is drawn its drawing time ahead, to be on screen when it is due
                due_now, next_due = self._release(now + self._draw_s)
                with self._lock:
                    fresh = self._latest is not None or bool(self._events)
                changed = fresh or key != self._view_key or self._dirty
                # a paced frame is drawn as soon as it is due (its due times set the rate)
                if (
                    due_now
                    or (changed and now - last >= period)
                    or now - last >= self.idle_redraw_s
                ):
                    self._drain()
                    self._present()
                    spent = time.monotonic() - now
                    self._draw_s = min(0.9 * self._draw_s + 0.1 * spent, period)
                    self._view_key = self._view_state()
                    self._dirty = False
                    last = now
                else:
                    wait = period - (now - last) if changed else 0.005
                    if next_due is not None:
                        wait = min(wait, next_due - self._draw_s - now)
                    time.sleep(min(max(wait, 0.0005), 0.005))
        except BaseException as e:
            self._error = e
        finally:
            try:
                self._shutdown()
            except BaseException as e:  # e.g. the recording's encoder: reported by close()
                self._error = self._error or e

    def _shutdown(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        if self._renderer is not None:
            self._renderer.release()
            self._renderer = None
        if self._backend is not None:
            self._backend.close()
            self._backend = None

    def on_beat(self, beat: BeatInfo) -> None:
        self._event(beat)

    def on_bar(self, bar: BarInfo) -> None:
        self._event(bar)

    def _event(self, ev: BeatInfo | BarInfo) -> None:
        """An event shows with the frames around it: with the next paced frame."""
        with self._lock:
            if self.threaded:
                self._pacer.add(ev, time.monotonic(), None)
                return
            self._events.append(ev)
            del self._events[:-64]

    def on_frame(self, frame: PoseFrame) -> None:
        self.frames_in += 1
        with self._lock:
            if self.threaded and frame.due > 0:  # drawn by the render thread at its time
                if self._pacer.held >= PACED_QUEUE:
                    self._pacer.flush()  # the render thread is far behind: drop them
                self._pacer.add(frame, time.monotonic(), frame.due)
                return
            self._latest = frame
        if not self.threaded and self._backend is not None:
            self._show()

    def close(self) -> None:
        if self.threaded and self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=10.0)
            self._thread = None
            if self.record and self._error is not None:
                raise RenderError(f"recording {self.record} failed: {self._error}") from self._error
        elif not self.threaded:
            self._shutdown()

    def stats(self) -> dict:
        return {
            "avatar_frames_in": self.frames_in,
            "avatar_frames_shown": self.frames_shown,
            "avatar_max_fps": self.max_fps or min(120.0, float(getattr(self._info, "fps", 60.0))),
            "avatar_frames_recorded": self.frames_recorded,
            "avatar_quit_requested": self.quit_requested,
            "avatar_error": None if self._error is None else str(self._error),
            "avatar_frames_paced": self._n_late,
            "avatar_shown_after_due_ms": self._late_stats(),
        }

    def _late_stats(self) -> dict | None:
        """Median, p90 of the absolute value and max of when (ms) the paced frames were on
        screen relative to their due time (positive: late); None if none."""
        n = min(self._n_late, LATE_RING)
        if n == 0:
            return None
        x = self._late_ms[:n]
        return {
            "median": round(float(np.median(x)), 3),
            "p90_abs": round(float(np.percentile(np.abs(x), 90)), 3),
            "max": round(float(x.max()), 3),
        }
