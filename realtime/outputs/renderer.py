"""The moderngl avatar renderer: a dancer of shaded capsules on a gridded floor, with a HUD.

One :class:`Renderer` draws into any moderngl framebuffer (the contexts belong to
:mod:`.gl_backends`). With an ``avatar`` (:mod:`.avatar_model`) the dancer is that skinned
mesh (:mod:`.avatar_skin`, linear-blend skinning in ``skin.vert``) instead of capsules; the
capsule model still places the floor, the camera and the blob shadow. Scene conventions: the kinematics glossary (y up, right-handed, dancer
faces +z) with lengths converted to **metres** (:func:`~.humanoid.metres_per_unit`). The
body (:class:`~.avatar_body.BodyModel`) is tapered capsules drawn in one instanced draw
call; the floor has a grid and a soft blob shadow (the capsules splatted into a small
coverage texture, applied in one floor quad); the HUD (:mod:`.hud`) is drawn last.
Shaders are files in ``shaders/`` (``limb``, ``floor``, ``shadow``, ``shadow_apply``,
``hud``).
"""

from __future__ import annotations

import numpy as np

from learn2dance.realtime.engine.sinks import PoseFrame
from learn2dance.realtime.errors import L2DError
from learn2dance.realtime.motion.kinematics import Skeleton, forward_kinematics
from learn2dance.realtime.outputs.avatar_body import BodyModel, Style
from learn2dance.realtime.outputs.avatar_model import AvatarModel
from learn2dance.realtime.outputs.avatar_skin import SkinnedMesh
from learn2dance.realtime.outputs.camera import OrbitCamera
from learn2dance.realtime.outputs.hud import FontAtlas, HudState, hud_vertices
from learn2dance.shaders import read_shader


class RenderError(L2DError):
    """No OpenGL context could be created, or a shader failed to compile."""


_GRID_STEP_M = 0.5  # grid line spacing, metres
_SHADOW_PX = 128  # side of the shadow coverage texture, pixels
_MAX_CAPS = 64  # must match MAX_CAPS in limb.vert


class Renderer:
    """Draws one skeleton's dancer + floor + HUD into a moderngl framebuffer.

    Parameters
    ----------
    ctx : a moderngl context (from a backend)
    skeleton : the joint hierarchy of the poses to come
    style : colours (:class:`~.avatar_body.Style`)
    floor_y : floor height in skeleton units; ``None`` puts the floor under the lowest
        body point of the first pose drawn
    hud : draw the HUD

    Use :meth:`set_pose` (or :meth:`on_frame`) then :meth:`draw`.
    """

    def __init__(
        self,
        ctx,
        skeleton: Skeleton,
        *,
        style: Style | None = None,
        floor_y: float | None = None,
        hud: bool = True,
        mapping: dict[int, str] | None = None,
        avatar: AvatarModel | None = None,
    ) -> None:
        self.ctx = ctx
        self.skeleton = skeleton
        self.style = style or Style()
        self.body = BodyModel.build(skeleton, self.style, mapping)
        self.camera = OrbitCamera()
        self.hud = HudState()
        self.show_hud = hud
        self._floor_y_m = None if floor_y is None else float(floor_y) * self.body.scale
        self._compile_programs()
        self._make_body_buffers()
        self._make_floor_buffers()
        self._root_xz = np.zeros(2)
        self._make_hud_buffers()
        self._points: np.ndarray | None = None
        self.frames_drawn = 0
        self._text_cache: dict = {}
        self.skin = None if avatar is None else SkinnedMesh(ctx, avatar, skeleton)
        self.set_rest_pose()

    def _compile_programs(self) -> None:
        ctx = self.ctx

        def program(vert: str, frag: str):
            return ctx.program(vertex_shader=read_shader(vert), fragment_shader=read_shader(frag))

        try:
            self._limb_prog = program("limb.vert", "limb.frag")
            self._floor_prog = program("floor.vert", "floor.frag")
            self._hud_prog = program("hud.vert", "hud.frag")
            self._shadow_prog = program("shadow.vert", "shadow.frag")
            self._apply_prog = program("shadow_apply.vert", "shadow_apply.frag")
        except Exception as e:  # moderngl raises its own Error type
            raise RenderError(f"shader compile/link failed: {e}") from e

    def _make_body_buffers(self) -> None:
        """The capsule mesh (one box per capsule), the per-capsule instance buffer and the
        colours."""
        ctx = self.ctx
        n = len(self.body.cap_a)
        if n > _MAX_CAPS:
            raise RenderError(f"skeleton needs {n} capsules, the renderer supports {_MAX_CAPS}")
        box = _box_mesh()
        rep = np.concatenate([np.c_[box, np.full(len(box), c)] for c in range(n)])
        self._mesh_vbo = ctx.buffer(rep.astype("f4").tobytes())
        self._inst = np.zeros((n, 8), dtype="f4")  # a.xyz, ra, b.xyz, rb (metres)
        self._inst_vbo = ctx.buffer(reserve=max(self._inst.nbytes, 64), dynamic=True)
        colors = np.zeros((_MAX_CAPS, 3), "f4")
        colors[:n] = self.body.cap_color
        self._limb_prog["u_color"].write(colors.tobytes())
        self._limb_vao = ctx.vertex_array(
            self._limb_prog,
            [(self._mesh_vbo, "3f 1f", "in_corner", "in_cap")],
        )
        self._n_mesh = rep.shape[0]
        self._n_inst = n

    def _make_floor_buffers(self) -> None:
        """Floor disc, grid lines and the shadow coverage texture."""
        ctx = self.ctx
        disc, lines = _floor_meshes()
        self._disc_vbo = ctx.buffer(disc.astype("f4").tobytes())
        self._grid_vbo = ctx.buffer(lines.astype("f4").tobytes())
        self._floor_vao = ctx.vertex_array(self._floor_prog, [(self._disc_vbo, "2f", "in_xz")])
        self._grid_vao = ctx.vertex_array(self._floor_prog, [(self._grid_vbo, "2f", "in_xz")])
        self._shadow_vao = ctx.vertex_array(
            self._shadow_prog, [(self._inst_vbo, "4f 4f/i", "in_a", "in_b")]
        )
        self._apply_vao = ctx.vertex_array(self._apply_prog, [])
        self._shadow_tex = ctx.texture((_SHADOW_PX, _SHADOW_PX), 1)
        self._shadow_tex.repeat_x = self._shadow_tex.repeat_y = False
        self._shadow_fbo = ctx.framebuffer(self._shadow_tex)

    def _make_hud_buffers(self) -> None:
        """The font atlas texture and the HUD vertex buffer."""
        import moderngl

        ctx = self.ctx
        self.font = FontAtlas()
        self._font_tex = ctx.texture(self.font.image.shape[::-1], 1, self.font.image.tobytes())
        self._font_tex.build_mipmaps()
        self._font_tex.filter = (moderngl.LINEAR_MIPMAP_LINEAR, moderngl.LINEAR)
        self._hud_vbo = ctx.buffer(reserve=9 * 4 * 6 * 512, dynamic=True)
        self._hud_vao = ctx.vertex_array(
            self._hud_prog,
            [(self._hud_vbo, "2f 2f 4f 1f", "in_pos", "in_uv", "in_color", "in_mode")],
        )
        self._moderngl = moderngl

    # --- state ----------------------------------------------------------------------
    def set_rest_pose(self) -> None:
        """Show the rest pose (does not place the floor or move the camera's clock)."""
        j = self.skeleton.n_joints
        self._apply(np.zeros(3), np.zeros((j, 3)), 0.0, place_floor=False)
        self.camera._last_t = None

    def set_pose(self, root_pos: np.ndarray, angles: np.ndarray, t: float = 0.0) -> None:
        """Pose to draw next: ``root_pos`` (3,) skeleton units, ``angles`` (J, 3) degrees,
        at audio time ``t`` s (drives the camera's follow smoothing). The first pose set
        places the floor under the body's lowest point unless ``floor_y`` was given."""
        self._apply(root_pos, angles, t, place_floor=True)

    def _apply(self, root_pos, angles, t: float, place_floor: bool) -> None:
        ang = np.asarray(angles, float).reshape(1, self.skeleton.n_joints, 3)
        rp = np.asarray(root_pos, float).reshape(1, 3)
        gpos, grot = forward_kinematics(self.skeleton, rp, ang)
        pts = self.body.points(gpos[0], grot[0])
        self._points = pts
        if self.skin is not None:
            self.skin.set_pose(rp[0], ang[0], (gpos, grot))
        a, b = pts[self.body.cap_a], pts[self.body.cap_b]
        r = self.body.cap_r
        if place_floor and self._floor_y_m is None:
            self._floor_y_m = float(min((a[:, 1] - r[:, 0]).min(), (b[:, 1] - r[:, 1]).min()))
        self._inst[:, 0:3], self._inst[:, 3] = a, r[:, 0]
        self._inst[:, 4:7], self._inst[:, 7] = b, r[:, 1]
        root_m = gpos[0, 0] * self.body.scale
        self._root_xz = np.array([root_m[0], root_m[2]])
        top = float(max((a[:, 1] + r[:, 0]).max(), (b[:, 1] + r[:, 1]).max()))
        floor = self._floor_y_m if self._floor_y_m is not None else top - self.body.height_m
        self.camera.update(self._root_xz, t, extent=(top - floor) * 1.04)

    def on_frame(self, frame: PoseFrame) -> None:
        """Take a pose frame (pose + HUD time / bar phase)."""
        self.hud.on_frame(frame)
        self.set_pose(frame.root_pos, frame.angles, frame.t)

    @property
    def floor_y(self) -> float:
        """Floor height in metres."""
        if self._floor_y_m is None:
            a = self._inst[:, 1] - self._inst[:, 3]
            b = self._inst[:, 5] - self._inst[:, 7]
            return float(min(a.min(), b.min()))
        return self._floor_y_m

    def bounds_ndc(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) of the body's points in normalised device coordinates (for tests)."""
        vp, _, _ = self.camera.matrices(width / height, self.body.height_m, self.floor_y)
        p = np.c_[self._points, np.ones(len(self._points))] @ vp.T
        ndc = p[:, :2] / p[:, 3:4]
        return ndc.min(axis=0), ndc.max(axis=0)

    # --- drawing --------------------------------------------------------------------
    def draw(self, fbo, width: int, height: int) -> None:
        """Draw the scene into ``fbo`` (a moderngl Framebuffer) of size width x height px."""
        ctx, mgl = self.ctx, self._moderngl
        floor_y = self.floor_y
        vp, inv, eye = self.camera.matrices(width / max(height, 1), self.body.height_m, floor_y)
        ctx.disable(mgl.DEPTH_TEST | mgl.BLEND | mgl.CULL_FACE)
        self._inst_vbo.write(self._inst.tobytes())
        vp_bytes = vp.T.astype("f4").tobytes()
        shadow_rect = self._draw_shadow_map(floor_y)
        fbo.use()
        ctx.viewport = (0, 0, width, height)
        ctx.clear(*self.style.background, 1.0, depth=1.0)
        self._draw_floor(vp_bytes, eye, floor_y, shadow_rect)
        if self.skin is not None:
            self.skin.draw(vp_bytes, eye)
        else:
            self._draw_body(vp_bytes, eye, floor_y)
        if self.show_hud and self.hud.visible:
            self._draw_hud(width, height)
        self.frames_drawn += 1

    def _shadow_rect(self, floor_y: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """(centre, half size) of the floor rectangle (x, z metres) the shadow can reach:
        the shadow casters' footprints grown by their blur."""
        ns = self.body.n_shadow
        a4, b4 = self._inst[:ns, 0:4], self._inst[:ns, 4:8]
        reach = (
            np.maximum(a4[:, 3], b4[:, 3]) * 1.8
            + 0.3 * np.maximum(np.maximum(a4[:, 1], b4[:, 1]) - floor_y, 0.0)
            + 0.03
        )
        lo = np.minimum(a4[:, [0, 2]], b4[:, [0, 2]]) - reach[:, None]
        hi = np.maximum(a4[:, [0, 2]], b4[:, [0, 2]]) + reach[:, None]
        if ns == 0:  # nothing casts a shadow: an empty rectangle far away
            lo, hi = np.array([1e4, 1e4]), np.array([1e4 + 1e-3, 1e4 + 1e-3])
        else:
            lo, hi = lo.min(axis=0), hi.max(axis=0)
        s_center = (float(lo[0] + hi[0]) / 2, float(lo[1] + hi[1]) / 2)
        half = (float(hi[0] - lo[0]) / 2 + 1e-3, float(hi[1] - lo[1]) / 2 + 1e-3)
        return s_center, half

    def _draw_shadow_map(self, floor_y: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """Soft blob shadows, step 1: the capsule blobs into the small coverage texture
        (blend MAX). Returns the shadow rectangle (:meth:`_shadow_rect`)."""
        ctx, mgl = self.ctx, self._moderngl
        s_center, half = self._shadow_rect(floor_y)
        sp = self._shadow_prog
        sp["u_center"].value = s_center
        sp["u_half"].value = half
        sp["u_floor_y"].value = floor_y
        ctx.enable(mgl.BLEND)
        self._shadow_fbo.use()
        ctx.viewport = (0, 0, _SHADOW_PX, _SHADOW_PX)
        ctx.clear(0.0, 0.0, 0.0, 1.0)
        ctx.blend_func = mgl.ONE, mgl.ONE
        ctx.blend_equation = mgl.MAX
        self._shadow_vao.render(mgl.TRIANGLES, vertices=6, instances=self.body.n_shadow)
        ctx.blend_equation = mgl.FUNC_ADD
        ctx.disable(mgl.BLEND)
        return s_center, half

    def _draw_floor(
        self,
        vp_bytes: bytes,
        eye: np.ndarray,
        floor_y: float,
        shadow_rect: tuple[tuple[float, float], tuple[float, float]],
    ) -> None:
        """The floor disc and grid lines (shaded per vertex: pool, fog, fade), then the
        shadow: one floor quad multiplies the floor by (1 - strength * coverage)."""
        ctx, mgl, st = self.ctx, self._moderngl, self.style
        center = (float(self._root_xz[0]), float(self._root_xz[1]))
        fp = self._floor_prog
        fp["u_viewproj"].write(vp_bytes)
        fp["u_floor_y"].value = floor_y
        fp["u_center"].value = center
        fp["u_eye"].value = tuple(eye)
        fp["u_fog_color"].value = st.background
        fp["u_origin"].value = center
        fp["u_base_color"].value = st.floor
        fp["u_alpha"].value = 1.0
        self._floor_vao.render(mgl.TRIANGLES)
        ctx.enable(mgl.BLEND)
        ctx.blend_func = mgl.SRC_ALPHA, mgl.ONE_MINUS_SRC_ALPHA
        step = _GRID_STEP_M
        fp["u_origin"].value = (round(center[0] / step) * step, round(center[1] / step) * step)
        fp["u_base_color"].value = st.grid
        fp["u_alpha"].value = 0.7
        self._grid_vao.render(mgl.LINES)
        ctx.enable(mgl.BLEND)
        s_center, half = shadow_rect
        ap = self._apply_prog
        ap["u_viewproj"].write(vp_bytes)
        ap["u_center"].value = s_center
        ap["u_half"].value = half
        ap["u_floor_y"].value = floor_y
        ap["u_strength"].value = 0.72
        self._shadow_tex.use(1)
        ap["u_shadow"].value = 1
        ctx.blend_func = mgl.DST_COLOR, mgl.ZERO
        self._apply_vao.render(mgl.TRIANGLES, vertices=6)
        ctx.disable(mgl.BLEND)

    def _draw_body(self, vp_bytes: bytes, eye: np.ndarray, floor_y: float) -> None:
        """The capsules: one instanced draw call (depth test, back faces culled)."""
        ctx, mgl = self.ctx, self._moderngl
        ctx.enable(mgl.DEPTH_TEST | mgl.CULL_FACE)
        lp = self._limb_prog
        lp["u_viewproj"].write(vp_bytes)
        lp["u_eye"].value = tuple(eye)
        light = np.array([0.45, 0.85, 0.55])
        lp["u_light_dir"].value = tuple(light / np.linalg.norm(light))
        lp["u_floor_y"].value = floor_y
        ua = np.zeros((_MAX_CAPS, 4), "f4")
        ub = np.zeros((_MAX_CAPS, 4), "f4")
        ua[: self._n_inst], ub[: self._n_inst] = self._inst[:, 0:4], self._inst[:, 4:8]
        lp["u_a"].write(ua.tobytes())
        lp["u_b"].write(ub.tobytes())
        self._limb_vao.render(mgl.TRIANGLES, vertices=self._n_mesh)
        ctx.disable(mgl.CULL_FACE)

    def _draw_hud(self, width: int, height: int) -> None:
        ctx, mgl = self.ctx, self._moderngl
        arr, n_panels = hud_vertices(
            self.font, self._text_cache, self.hud, self.style, width, height
        )
        nbytes = arr.nbytes
        if nbytes > self._hud_vbo.size:
            self._hud_vbo.orphan(nbytes * 2)
        self._hud_vbo.write(arr.tobytes())
        ctx.disable(mgl.DEPTH_TEST | mgl.BLEND)
        self._hud_prog["u_screen"].value = (float(width), float(height))
        self._font_tex.use(0)
        self._hud_prog["u_font"].value = 0
        if n_panels:
            self._hud_prog["u_solid"].value = 1
            self._hud_vao.render(mgl.TRIANGLES, vertices=n_panels)
            self._hud_prog["u_solid"].value = 0
        ctx.enable(mgl.BLEND)
        ctx.blend_func = mgl.SRC_ALPHA, mgl.ONE_MINUS_SRC_ALPHA
        self._hud_vao.render(mgl.TRIANGLES, vertices=arr.shape[0] - n_panels, first=n_panels)
        ctx.disable(mgl.BLEND)

    def release(self) -> None:
        if self.skin is not None:
            self.skin.release()
        for obj in (
            self._apply_vao,
            self._apply_prog,
            self._shadow_fbo,
            self._shadow_tex,
            self._disc_vbo,
            self._grid_vbo,
            self._grid_vao,
            self._shadow_vao,
            self._shadow_prog,
            self._limb_vao,
            self._floor_vao,
            self._hud_vao,
            self._mesh_vbo,
            self._inst_vbo,
            self._hud_vbo,
            self._font_tex,
            self._limb_prog,
            self._floor_prog,
            self._hud_prog,
        ):
            obj.release()


def _floor_meshes(
    radius_m: float = 26.0, half_grid_m: float = 6.0
) -> tuple[np.ndarray, np.ndarray]:
    """Floor geometry around the origin, metres: a radial disc as triangles (V, 2) (denser
    near the centre) and grid lines as line-segment vertex pairs (L, 2), subdivided so
    the per-vertex fog and pool vary smoothly along them."""
    n_ring, n_sec = 9, 28
    radii = radius_m * (np.arange(n_ring + 1) / n_ring) ** 2
    ang = 2 * np.pi * np.arange(n_sec + 1) / n_sec
    tris = []
    for i in range(n_ring):
        r0, r1 = radii[i], radii[i + 1]
        for k in range(n_sec):
            a0, a1 = ang[k], ang[k + 1]
            p00 = (r0 * np.cos(a0), r0 * np.sin(a0))
            p01 = (r0 * np.cos(a1), r0 * np.sin(a1))
            p10 = (r1 * np.cos(a0), r1 * np.sin(a0))
            p11 = (r1 * np.cos(a1), r1 * np.sin(a1))
            tris.extend([p00, p10, p11, p00, p11, p01])
    ks = np.arange(-half_grid_m, half_grid_m + 1e-9, _GRID_STEP_M)
    t = np.linspace(-half_grid_m, half_grid_m, 7)
    segs = []
    for k in ks:
        for a, b in zip(t[:-1], t[1:], strict=True):
            segs.extend([(k, a), (k, b), (a, k), (b, k)])
    lines = np.array(segs, float)
    # order as pairs: (k,a)-(k,b) and (a,k)-(b,k)
    lines = lines.reshape(-1, 4, 2)[:, [0, 1, 2, 3]].reshape(-1, 2)
    return np.array(tris, float), lines


def _box_mesh() -> np.ndarray:
    """The 12 outward-facing (counter-clockwise) triangles of the cube [-1, 1]^3: (36, 3)."""
    faces = [
        ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
        ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
        ((0, 1, 0), (0, 0, 1), (1, 0, 0)),
        ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
        ((0, 0, 1), (1, 0, 0), (0, 1, 0)),
        ((0, 0, -1), (0, 1, 0), (1, 0, 0)),
    ]
    tris = []
    for n, u, v in faces:
        n, u, v = np.array(n), np.array(u), np.array(v)
        c = [n - u - v, n + u - v, n + u + v, n - u + v]
        tris.extend([c[0], c[1], c[2], c[0], c[2], c[3]])
    return np.array(tris, float)
