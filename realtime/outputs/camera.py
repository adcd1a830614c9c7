"""The avatar's camera: an orbit camera that follows the dancer and frames the whole body.

Matrices are (4, 4) numpy arrays acting on column vectors (OpenGL conventions); positions
in metres, y up, the dancer faces +z (the kinematics glossary).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def perspective(fovy_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL projection matrix (4, 4) acting on column vectors."""
    f = 1.0 / math.tan(math.radians(fovy_deg) / 2)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """View matrix (4, 4) of a camera at ``eye`` looking at ``target`` (``up`` default +y)."""
    up = np.array([0.0, 1.0, 0.0]) if up is None else up
    f = target - eye
    f = f / np.linalg.norm(f)
    s = np.cross(f, up)
    s = s / max(np.linalg.norm(s), 1e-9)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


@dataclass
class OrbitCamera:
    """A camera that follows the dancer and frames the whole body.

    ``yaw_deg`` 0 looks at the dancer's front (camera on +z); ``pitch_deg`` > 0 looks down;
    ``zoom`` multiplies the framing distance. The follow target glides to the floor point
    under the hips with time constant ``follow_s`` (seconds of audio time).
    """

    yaw_deg: float = 28.0
    pitch_deg: float = 10.0
    zoom: float = 1.0
    fovy_deg: float = 32.0
    follow: bool = True
    follow_s: float = 0.6
    target: np.ndarray | None = None
    extent: float | None = None  # smoothed height to frame (metres above the floor)
    _last_t: float | None = None

    def orbit(self, dyaw_deg: float, dpitch_deg: float) -> None:
        self.yaw_deg = (self.yaw_deg + dyaw_deg) % 360.0
        self.pitch_deg = float(np.clip(self.pitch_deg + dpitch_deg, -5.0, 80.0))

    def zoom_by(self, factor: float) -> None:
        self.zoom = float(np.clip(self.zoom * factor, 0.25, 6.0))

    def recenter(self) -> None:
        self.target = None

    def update(self, hips_xz: np.ndarray, t: float, extent: float | None = None) -> None:
        """Follow the floor point ``hips_xz`` (metres) and the body's current height
        above the floor ``extent`` (metres; raised arms, jumps) at audio time ``t``."""
        goal = np.asarray(hips_xz, float)
        if self.target is None or self._last_t is None or not self.follow:
            self.target = goal.copy() if (self.target is None or self.follow) else self.target
            self.extent = extent
        else:
            dt = float(np.clip(t - self._last_t, 0.0, 0.5))
            a = 1.0 - math.exp(-dt / max(self.follow_s, 1e-3))
            self.target = self.target + a * (goal - self.target)
            if extent is not None:
                self.extent = (
                    extent if self.extent is None else self.extent + a * (extent - self.extent)
                )
        self._last_t = t

    def matrices(
        self, aspect: float, height_m: float, floor_y: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(viewproj (4,4), inverse viewproj (4,4), eye (3,)) for this aspect ratio."""
        tgt_xz = self.target if self.target is not None else np.zeros(2)
        if self.extent is not None:
            height_m = max(height_m, self.extent)
        target = np.array([tgt_xz[0], floor_y + 0.47 * height_m, tgt_xz[1]])
        half = math.tan(math.radians(self.fovy_deg) / 2)
        dist = 0.5 * height_m * 1.5 / half
        dist = max(dist, 0.5 * height_m * 1.0 / (half * aspect))
        dist *= self.zoom
        yaw, pitch = math.radians(self.yaw_deg), math.radians(self.pitch_deg)
        eye = target + dist * np.array(
            [math.sin(yaw) * math.cos(pitch), math.sin(pitch), math.cos(yaw) * math.cos(pitch)]
        )
        vp = perspective(self.fovy_deg, aspect, 0.05, 200.0) @ look_at(eye, target)
        return vp, np.linalg.inv(vp), eye
