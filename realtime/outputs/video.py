"""Video out: an H.264 .mp4 writer (imageio-ffmpeg, whose wheel ships ffmpeg), audio
muxing with that same ffmpeg binary, a PNG-sequence writer, and :class:`VideoSink`,
which renders the avatar headless (EGL) for the live engine or ``l2d render``.

Timing: video frame ``k`` shows time ``k / fps`` seconds of **audio time**, so the muxed
audio (started at 0) stays in sync. A pose stream at another rate is resampled by
holding the newest pose (frames are repeated or skipped, never interpolated).
"""

from __future__ import annotations

import queue
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

import numpy as np

from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo, PoseFrame, ShowInfo, Sink
from learn2dance.realtime.errors import L2DError, ParameterError


class VideoError(L2DError):
    """ffmpeg failed to encode or mux."""


#: containers :class:`VideoWriter` writes (H.264 video + AAC audio); ``.webm`` / ``.avi``
#: and anything else are refused up front (ffmpeg would fail, or mis-time, at the end)
VIDEO_SUFFIXES = (".mp4", ".m4v", ".mov", ".mkv")


def check_video_path(path: str | Path, option: str | None = None) -> Path:
    """Check up front that ``path`` is a writable video file name with a suffix in
    :data:`VIDEO_SUFFIXES` (raises :class:`ParameterError` naming ``option``)."""
    from learn2dance.realtime.paths import check_output_path

    return check_output_path(path, kind="file", option=option, suffixes=VIDEO_SUFFIXES)


def ffmpeg_exe() -> str:
    """Path of the ffmpeg binary bundled with imageio-ffmpeg."""
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


class VideoWriter:
    """Write (H, W, 3) uint8 RGB frames (row 0 at the top) to an .mp4 (H.264, yuv420p).

    Parameters
    ----------
    path : output file (.mp4)
    size : (width, height) in pixels; both must be even (yuv420p)
    fps : frames per second
    audio : optional audio file to mux in at close (any format ffmpeg reads), starting at
        ``audio_offset_s`` seconds into the file; the result is cut to the shorter stream
    quality : imageio-ffmpeg quality 0-10 (10 best), default 7
    preset : x264 speed preset ("ultrafast" for live recording, "veryfast" default)
    """

    def __init__(
        self,
        path: str | Path,
        size: tuple[int, int],
        fps: float,
        *,
        audio: str | Path | None = None,
        audio_offset_s: float = 0.0,
        quality: float = 7.0,
        preset: str = "veryfast",
    ) -> None:
        import imageio_ffmpeg

        w, h = int(size[0]), int(size[1])
        if w % 2 or h % 2 or w < 16 or h < 16:
            raise ParameterError(f"video size must be even and >= 16 px, got {w}x{h}")
        if not fps > 0:
            raise ParameterError(f"video fps must be > 0, got {fps}")
        self.path = check_video_path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise ParameterError(f"{self.path}: cannot create its directory ({e})") from e
        self.size = (w, h)
        self.fps = float(fps)
        self.audio = Path(audio) if audio else None
        if self.audio is not None and not self.audio.is_file():
            raise ParameterError(f"--audio {self.audio}: file not found")
        self.audio_offset_s = float(audio_offset_s)
        self._target = self.path
        if self.audio is not None:
            self._tmpdir = tempfile.mkdtemp(prefix="l2d-video-")
            self._target = Path(self._tmpdir) / ("video" + (self.path.suffix or ".mp4"))
        self._gen = imageio_ffmpeg.write_frames(
            str(self._target),
            self.size,
            fps=self.fps,
            codec="libx264",
            pix_fmt_in="rgb24",
            pix_fmt_out="yuv420p",
            quality=quality,
            macro_block_size=2,
            ffmpeg_log_level="error",
            output_params=["-preset", preset],
        )
        self._gen.send(None)
        self.frames = 0
        self._closed = False

    def write(self, image: np.ndarray) -> None:
        """Append one frame (H, W, 3) uint8."""
        img = np.asarray(image)
        if img.shape != (self.size[1], self.size[0], 3) or img.dtype != np.uint8:
            raise ParameterError(
                f"frame must be ({self.size[1]}, {self.size[0]}, 3) uint8, got {img.shape} {img.dtype}"
            )
        self._gen.send(np.ascontiguousarray(img))
        self.frames += 1

    def close(self) -> Path:
        """Finish the file (and mux the audio); returns the output path."""
        if self._closed:
            return self.path
        self._closed = True
        self._gen.close()
        if self.audio is not None:
            try:
                mux_audio(self._target, self.audio, self.path, offset_s=self.audio_offset_s)
            finally:
                shutil.rmtree(self._tmpdir, ignore_errors=True)
        return self.path


def mux_audio(
    video: str | Path, audio: str | Path, out: str | Path, *, offset_s: float = 0.0
) -> Path:
    """Copy the video stream of ``video`` and encode ``audio`` (AAC 192 kb/s, from
    ``offset_s`` s) into ``out``, cut to the shorter of the two."""
    cmd = [ffmpeg_exe(), "-y", "-v", "error", "-i", str(video)]
    if offset_s > 0:
        cmd += ["-ss", f"{offset_s:.6f}"]
    cmd += ["-i", str(audio), "-map", "0:v:0", "-map", "1:a:0", "-c:v", "copy"]
    cmd += ["-c:a", "aac", "-b:a", "192k", "-shortest", str(out)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise VideoError(f"ffmpeg could not mux {audio} into {out}: {r.stderr.strip()[-400:]}")
    return Path(out)


def probe(path: str | Path) -> dict:
    """What ffmpeg sees in a media file: ``{"frames": n, "seconds": s, "audio": bool,
    "video": bool}`` (frames counted by decoding, via imageio-ffmpeg)."""
    import imageio_ffmpeg

    p = Path(path)
    if not p.is_file():
        raise ParameterError(f"{p}: file not found")
    r = subprocess.run([ffmpeg_exe(), "-hide_banner", "-i", str(p)], capture_output=True, text=True)
    streams = [ln for ln in r.stderr.splitlines() if "Stream #" in ln]
    nframes, secs = imageio_ffmpeg.count_frames_and_secs(str(p))
    return {
        "frames": int(nframes),
        "seconds": float(secs),
        "video": any("Video:" in s for s in streams),
        "audio": any("Audio:" in s for s in streams),
    }


class AsyncWriter:
    """Runs a writer's ``write`` in its own thread behind a bounded queue, so a display
    loop never waits for the encoder's pipe. ``write`` blocks only when ``maxsize``
    frames are pending (so the recording keeps every frame and stays in sync); the
    frame passed must not be modified afterwards (pass a copy)."""

    def __init__(self, writer, maxsize: int = 12) -> None:
        self.writer = writer
        self.size, self.fps = writer.size, writer.fps
        self._q: queue.Queue = queue.Queue(maxsize=maxsize)
        self._error: BaseException | None = None
        self._t = threading.Thread(target=self._run, name="l2d-encoder", daemon=True)
        self._t.start()

    def _run(self) -> None:
        while True:
            img = self._q.get()
            if img is None:
                break
            if self._error is None:
                try:
                    self.writer.write(img)
                except BaseException as e:
                    self._error = e

    def write(self, image: np.ndarray) -> None:
        if self._error is not None:
            raise VideoError(f"encoder failed: {self._error}") from self._error
        self._q.put(image)

    def close(self) -> Path:
        self._q.put(None)
        self._t.join()
        out = self.writer.close()
        if self._error is not None:
            raise VideoError(f"encoder failed: {self._error}") from self._error
        return out


class FrameDirWriter:
    """Write frames as ``DIR/frame_000000.png`` ... (same interface as VideoWriter)."""

    def __init__(self, directory: str | Path, size: tuple[int, int], fps: float) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.size = (int(size[0]), int(size[1]))
        self.fps = float(fps)
        self.frames = 0

    def write(self, image: np.ndarray) -> None:
        from PIL import Image

        Image.fromarray(np.asarray(image)).save(
            self.dir / f"frame_{self.frames:06d}.png", compress_level=1
        )
        self.frames += 1

    def close(self) -> Path:
        return self.dir


# ----------------------------------------------------------------------------- sink


class VideoSink(Sink):
    """Renders the show headless and writes it as .mp4 (or PNGs with ``frames_dir``).

    Parameters
    ----------
    path : output .mp4 (None when only ``frames_dir`` is used)
    frames_dir : write PNG frames here instead of a video
    size : (width, height) pixels, default 1280x720
    fps : video frame rate; default: the show's pose rate
    audio : audio file muxed at close (video time 0 = audio time 0)
    hud : draw the HUD
    threaded : default True: render + encode in a worker thread behind a bounded queue of
        pose frames (the engine never waits; when the renderer falls behind, poses are
        dropped and counted, and the video holds the last pose, staying in sync).
        False renders inside ``on_frame`` (offline, e.g. ``l2d render``: nothing dropped).
    queue_size : bound of that queue, in pose frames (default 240: 4 s at 60 Hz)
    """

    name = "video"

    def __init__(
        self,
        path: str | Path | None = None,
        *,
        frames_dir: str | Path | None = None,
        size: tuple[int, int] = (1280, 720),
        fps: float | None = None,
        audio: str | Path | None = None,
        hud: bool = True,
        threaded: bool = True,
        queue_size: int = 240,
    ) -> None:
        if path is None and frames_dir is None:
            raise ParameterError("VideoSink needs an output path or frames_dir")
        self.path, self.frames_dir = path, frames_dir
        self.size, self.fps, self.audio, self.hud = size, fps, audio, hud
        self.threaded = threaded
        self._q: queue.Queue = queue.Queue(maxsize=max(1, queue_size))
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self.backend = None
        self.renderer = None
        self.writer = None
        self.frames_in = 0
        self.frames_written = 0
        self.frames_dropped = 0
        self._next_k = 0
        self._have_pose = False

    # setup / teardown (run in the thread that owns the GL context) ---------------------
    def _open(self, info: ShowInfo) -> None:
        from learn2dance.realtime.outputs.gl_backends import HeadlessBackend

        fps = float(self.fps or info.fps)
        self._fps = fps
        self.backend = HeadlessBackend(self.size)
        from learn2dance.realtime.outputs.avatar_choice import current_avatar

        self.renderer = self.backend.renderer(info.skeleton, hud=self.hud, avatar=current_avatar())
        self.renderer.hud.title = info.title
        self.renderer.hud.meter = info.meter
        if self.frames_dir is not None:
            self.writer = FrameDirWriter(self.frames_dir, self.size, fps)
        else:
            preset = "ultrafast" if self.threaded else "veryfast"
            self.writer = VideoWriter(self.path, self.size, fps, audio=self.audio, preset=preset)

    def _finish(self) -> None:
        try:
            if self.writer is not None:
                self.writer.close()
        finally:
            if self.renderer is not None:
                self.renderer.release()
            if self.backend is not None:
                self.backend.close()
            self.writer = self.renderer = self.backend = None

    def _handle(self, ev) -> None:
        r = self.renderer
        if isinstance(ev, BeatInfo):
            r.hud.on_beat(ev)
        elif isinstance(ev, BarInfo):
            r.hud.on_bar(ev)
        elif isinstance(ev, PoseFrame):
            # video frames k with k / fps <= t show this pose (the first pose also fills
            # the frames before it, so video time 0 is audio time 0)
            last = int(np.floor(ev.t * self._fps + 1e-6))
            if last < self._next_k:
                r.on_frame(ev)  # keep the camera and HUD current, no new video frame
                return
            r.on_frame(ev)
            while self._next_k <= last:
                r.hud.t = self._next_k / self._fps
                self.writer.write(self.backend.render(r))
                self._next_k += 1
                self.frames_written += 1

    def _worker(self) -> None:
        try:
            while True:
                ev = self._q.get()
                if ev is None:
                    break
                self._handle(ev)
        except BaseException as e:  # reported by stats()/close()
            self._error = e
        finally:
            try:
                self._finish()
            except BaseException as e:
                self._error = self._error or e

    def _put(self, ev) -> None:
        if self._error is not None:
            return
        try:
            self._q.put_nowait(ev)
        except queue.Full:
            if isinstance(ev, PoseFrame):
                self.frames_dropped += 1
            else:  # beats / bars are small: make room by dropping the oldest pose
                try:
                    self._q.get_nowait()
                    self.frames_dropped += 1
                    self._q.put_nowait(ev)
                except (queue.Empty, queue.Full):
                    pass

    # Sink hooks ----------------------------------------------------------------------
    def start(self, info: ShowInfo) -> None:
        if self.threaded:
            ready = threading.Event()

            def run() -> None:
                try:
                    self._open(info)
                except BaseException as e:
                    self._error = e
                    ready.set()
                    return
                ready.set()
                self._worker()

            self._thread = threading.Thread(target=run, name="l2d-video", daemon=True)
            self._thread.start()
            ready.wait(timeout=30.0)
            if self._error is not None:
                raise self._error
        else:
            self._open(info)

    def on_beat(self, beat: BeatInfo) -> None:
        self._put(beat) if self.threaded else self._handle(beat)

    def on_bar(self, bar: BarInfo) -> None:
        self._put(bar) if self.threaded else self._handle(bar)

    def on_frame(self, frame: PoseFrame) -> None:
        self.frames_in += 1
        self._put(frame) if self.threaded else self._handle(frame)

    def close(self) -> None:
        if self.threaded:
            if self._thread is not None:
                self._q.put(None)
                self._thread.join(timeout=120.0)
                self._thread = None
            if self._error is not None:
                raise VideoError(f"video sink failed: {self._error}") from self._error
        else:
            try:
                self._finish()
            except BaseException as e:
                self._error = self._error or e
                raise

    def stats(self) -> dict:
        return {
            "video_frames_in": self.frames_in,
            "video_frames_written": self.frames_written,
            "video_frames_dropped": self.frames_dropped,
            "video_error": None if self._error is None else str(self._error),
        }
