"""The skinned avatar's GPU side: vertex buffers, the joint-matrix texture and the draw
call (``skin.vert`` skins each vertex with up to 4 joints; ``skin.frag`` lights it)."""

from __future__ import annotations

import numpy as np

from learn2dance.realtime.errors import L2DError
from learn2dance.realtime.motion.kinematics import Skeleton
from learn2dance.realtime.outputs.avatar_model import AvatarModel
from learn2dance.realtime.outputs.avatar_rig import AvatarRig
from learn2dance.shaders import read_shader

_LIGHT = np.array([0.45, 0.85, 0.55]) / np.linalg.norm([0.45, 0.85, 0.55])


class SkinnedMesh:
    """One avatar on a moderngl context, posed by our skeleton's poses."""

    def __init__(self, ctx, model: AvatarModel, skeleton: Skeleton) -> None:  # noqa: ANN001
        import moderngl

        self.ctx, self.model, self._mgl = ctx, model, moderngl
        self.rig = AvatarRig(model, skeleton)
        try:
            self.prog = ctx.program(
                vertex_shader=read_shader("skin.vert"), fragment_shader=read_shader("skin.frag")
            )
        except Exception as e:  # moderngl raises its own Error type
            raise L2DError(f"skin shader compile/link failed: {e}") from e
        v = np.concatenate(
            [model.positions, model.normals, model.colors, model.joints, model.weights], axis=1
        ).astype("f4")
        self.vbo = ctx.buffer(v.tobytes())
        self.ibo = ctx.buffer(model.indices.astype("u4").tobytes())
        self.vao = ctx.vertex_array(
            self.prog,
            [
                (
                    self.vbo,
                    "3f 3f 4f 4f 4f",
                    "in_pos",
                    "in_normal",
                    "in_color",
                    "in_joints",
                    "in_weights",
                )
            ],
            index_buffer=self.ibo,
            index_element_size=4,
        )
        n = len(model.skin_node)
        self.tex = ctx.texture((4, n), 4, dtype="f4")
        self.tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.matrices = np.tile(np.eye(4), (n, 1, 1))

    def set_pose(
        self,
        root_pos: np.ndarray,
        angles: np.ndarray,
        fk: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """Pose (skeleton units, degrees) -> skinning matrices, uploaded at the next draw
        (``fk``: the pose's forward kinematics, if known; :meth:`.AvatarRig.pose`)."""
        self.matrices = self.rig.skin_matrices(root_pos, angles, fk)

    def draw(self, vp_bytes: bytes, eye: np.ndarray) -> None:
        ctx, mgl = self.ctx, self._mgl
        # texel (column c, row s) = column c of joint s's matrix
        self.tex.write(np.ascontiguousarray(self.matrices.transpose(0, 2, 1), dtype="f4").tobytes())
        ctx.enable(mgl.DEPTH_TEST)
        if not self.model.double_sided:  # glTF: counter-clockwise front faces
            ctx.front_face = "ccw"
            ctx.cull_face = "back"
            ctx.enable(mgl.CULL_FACE)
        self.tex.use(0)
        self.prog["u_joints"].value = 0
        self.prog["u_viewproj"].write(vp_bytes)
        self.prog["u_eye"].value = tuple(float(x) for x in eye)
        self.prog["u_light_dir"].value = tuple(float(x) for x in _LIGHT)
        self.vao.render(mgl.TRIANGLES)
        ctx.disable(mgl.CULL_FACE)

    def release(self) -> None:
        for obj in (self.vao, self.vbo, self.ibo, self.tex, self.prog):
            obj.release()
