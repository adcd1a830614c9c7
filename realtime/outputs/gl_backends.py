"""The OpenGL contexts the avatar :class:`~.renderer.Renderer` draws in.

- :class:`HeadlessBackend`: ``moderngl.create_context(standalone=True, backend="egl")``,
  an offscreen framebuffer, :meth:`HeadlessBackend.render` returns an (H, W, 3) uint8 image
  (the video sink, ``l2d render``);
- :class:`WindowBackend`: a glfw window (resizable, vsync). Keys: **F** fullscreen,
  **Space** pause, **H** hides the HUD, **Q** / **Esc** quit. Mouse: left-drag orbits,
  wheel zooms, right-click re-centres the camera.
"""

from __future__ import annotations

import numpy as np

from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import Skeleton
from learn2dance.realtime.outputs.renderer import Renderer, RenderError


def _egl_release_thread() -> None:
    """Unbind any EGL context from this thread (``eglReleaseThread``). A thread that
    used the headless EGL backend must do this before GLX (glfw's window context) can
    make a context current, or X fails with BadAccess in X_GLXMakeCurrent."""
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("EGL") or "libEGL.so.1"
    try:
        lib = ctypes.CDLL(name)
        lib.eglReleaseThread()
    except (OSError, AttributeError):  # no EGL on this machine: nothing to release
        pass


class HeadlessBackend:
    """An offscreen EGL context (Mesa llvmpipe on CPU) and framebuffer.

    Parameters
    ----------
    size : (width, height) in pixels
    samples : MSAA samples (0 = off; 4 costs ~2x on llvmpipe)
    """

    def __init__(self, size: tuple[int, int] = (1280, 720), *, samples: int = 0) -> None:
        import moderngl

        w, h = (int(size[0]), int(size[1]))
        if w < 16 or h < 16:
            raise ParameterError(f"render size must be at least 16x16 px, got {w}x{h}")
        try:
            self.ctx = moderngl.create_context(standalone=True, backend="egl")
        except Exception as e:
            raise RenderError(
                f"cannot create a headless EGL context ({e}); is Mesa EGL installed?"
            ) from e
        limit = int(self.ctx.info.get("GL_MAX_RENDERBUFFER_SIZE") or 0)
        if limit and max(w, h) > limit:
            self.ctx.release()
            _egl_release_thread()
            raise ParameterError(
                f"render size {w}x{h} is larger than this OpenGL driver's limit "
                f"({limit} px per side)"
            )
        self.size = (w, h)
        self.samples = int(samples)
        self._color = self.ctx.renderbuffer((w, h), 4, samples=self.samples)
        self._depth = self.ctx.depth_renderbuffer((w, h), samples=self.samples)
        self.fbo = self.ctx.framebuffer(self._color, self._depth)
        if self.samples:
            self._rcolor = self.ctx.renderbuffer((w, h), 4)
            self._resolve = self.ctx.framebuffer(self._rcolor)
        else:
            self._resolve = self.fbo
        self._buf = bytearray(w * h * 3)

    def renderer(self, skeleton: Skeleton, **kw) -> Renderer:
        """A :class:`Renderer` on this backend's context."""
        return Renderer(self.ctx, skeleton, **kw)

    def render(self, renderer: Renderer) -> np.ndarray:
        """Draw and read back one frame: (H, W, 3) uint8, row 0 at the top."""
        w, h = self.size
        renderer.draw(self.fbo, w, h)
        if self.samples:
            self.ctx.copy_framebuffer(self._resolve, self.fbo)
        self._resolve.read_into(self._buf, components=3, alignment=1)
        return np.frombuffer(self._buf, np.uint8).reshape(h, w, 3)[::-1]

    def close(self) -> None:
        self.fbo.release()
        self.ctx.release()
        _egl_release_thread()


class WindowBackend:
    """A glfw window with an OpenGL 3.3 core context (vsync by default).

    Keys: F toggles fullscreen, Space pauses, H hides the HUD, Q or Esc quits. Mouse:
    left-drag orbits, wheel zooms, right-click re-centres. ``should_close`` and ``paused``
    are the flags. ``samples``: MSAA samples of the window (4; use 0 on a CPU renderer).
    """

    def __init__(
        self,
        size: tuple[int, int] = (1280, 720),
        *,
        title: str = "learn2dance",
        vsync: bool = True,
        fullscreen: bool = False,
        visible: bool = True,
        samples: int = 4,
    ) -> None:
        import glfw
        import moderngl

        self._glfw = glfw
        if not glfw.init():
            raise RenderError(
                "glfw.init() failed (no display? set DISPLAY or use the headless backend)"
            )
        glfw.window_hint(glfw.CONTEXT_VERSION_MAJOR, 3)
        glfw.window_hint(glfw.CONTEXT_VERSION_MINOR, 3)
        glfw.window_hint(glfw.OPENGL_PROFILE, glfw.OPENGL_CORE_PROFILE)
        glfw.window_hint(glfw.OPENGL_FORWARD_COMPAT, True)
        glfw.window_hint(glfw.RESIZABLE, True)
        glfw.window_hint(glfw.VISIBLE, bool(visible))
        glfw.window_hint(glfw.SAMPLES, int(samples))
        self._windowed_size = (int(size[0]), int(size[1]))
        self.window = glfw.create_window(
            self._windowed_size[0], self._windowed_size[1], title, None, None
        )
        if not self.window:
            glfw.terminate()
            raise RenderError("glfw could not create a window with an OpenGL 3.3 context")
        _egl_release_thread()
        glfw.make_context_current(self.window)
        glfw.swap_interval(1 if vsync else 0)
        self.ctx = moderngl.create_context()
        self.should_close = False
        self.paused = False
        self.fullscreen = False
        self._drag: tuple[float, float] | None = None
        self._windowed_pos = glfw.get_window_pos(self.window)
        self.renderer_ref: Renderer | None = None
        glfw.set_key_callback(self.window, self._on_key)
        glfw.set_mouse_button_callback(self.window, self._on_button)
        glfw.set_cursor_pos_callback(self.window, self._on_cursor)
        glfw.set_scroll_callback(self.window, self._on_scroll)
        if fullscreen:
            self.toggle_fullscreen()

    def renderer(self, skeleton: Skeleton, **kw) -> Renderer:
        r = Renderer(self.ctx, skeleton, **kw)
        self.renderer_ref = r
        return r

    @property
    def size(self) -> tuple[int, int]:
        return self._glfw.get_framebuffer_size(self.window)

    # input ---------------------------------------------------------------------------
    def _on_key(self, win, key, scancode, action, mods) -> None:
        glfw = self._glfw
        if action != glfw.PRESS:
            return
        if key in (glfw.KEY_Q, glfw.KEY_ESCAPE):
            self.should_close = True
        elif key == glfw.KEY_SPACE:
            self.paused = not self.paused
        elif key == glfw.KEY_F:
            self.toggle_fullscreen()
        elif key == glfw.KEY_H and self.renderer_ref is not None:
            self.renderer_ref.hud.visible = not self.renderer_ref.hud.visible

    def _on_button(self, win, button, action, mods) -> None:
        glfw = self._glfw
        if button == glfw.MOUSE_BUTTON_LEFT:
            self._drag = glfw.get_cursor_pos(win) if action == glfw.PRESS else None
        elif button == glfw.MOUSE_BUTTON_RIGHT and action == glfw.PRESS and self.renderer_ref:
            self.renderer_ref.camera.recenter()

    def _on_cursor(self, win, x, y) -> None:
        if self._drag is not None and self.renderer_ref is not None:
            dx, dy = x - self._drag[0], y - self._drag[1]
            self.renderer_ref.camera.orbit(-dx * 0.3, dy * 0.3)
            self._drag = (x, y)

    def _on_scroll(self, win, dx, dy) -> None:
        if self.renderer_ref is not None:
            self.renderer_ref.camera.zoom_by(0.9**dy)

    def toggle_fullscreen(self) -> None:
        glfw = self._glfw
        if not self.fullscreen:
            mon = glfw.get_primary_monitor()
            mode = glfw.get_video_mode(mon) if mon else None
            if mode is None:
                return
            self._windowed_pos = glfw.get_window_pos(self.window)
            self._windowed_size = glfw.get_window_size(self.window)
            glfw.set_window_monitor(
                self.window, mon, 0, 0, mode.size.width, mode.size.height, mode.refresh_rate
            )
        else:
            x, y = self._windowed_pos
            glfw.set_window_monitor(self.window, None, x, y, *self._windowed_size, 0)
        self.fullscreen = not self.fullscreen

    # frames --------------------------------------------------------------------------
    def poll(self) -> None:
        self._glfw.poll_events()
        if self._glfw.window_should_close(self.window):
            self.should_close = True

    def present(self, renderer: Renderer) -> None:
        """Draw into the window and swap (blocks until vblank when vsync is on)."""
        w, h = self.size
        if w > 0 and h > 0:
            renderer.hud.paused = self.paused
            renderer.draw(self.ctx.screen, w, h)
        self._glfw.swap_buffers(self.window)

    def read(self) -> np.ndarray:
        """The back buffer just drawn: (H, W, 3) uint8, row 0 at the top."""
        w, h = self.size
        data = self.ctx.screen.read(viewport=(0, 0, w, h), components=3, alignment=1)
        return np.frombuffer(data, np.uint8).reshape(h, w, 3)[::-1]

    def close(self) -> None:
        try:
            self.ctx.release()
        finally:
            self._glfw.destroy_window(self.window)
            self._glfw.terminate()
