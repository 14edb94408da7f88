"""Turntable orbit camera (Y up, metres) and the 4x4 matrices OpenGL needs.

Matrices are returned in the usual maths layout (``M @ [x, y, z, 1]``), float32.
OpenGL wants column-major memory: upload ``gl_bytes(M)`` (which is ``M.T.tobytes()``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

PITCH_LIMIT_DEG = 89.0


def gl_bytes(m: np.ndarray) -> bytes:
    """Column-major float32 bytes of a (4, 4) matrix, ready for ``uniform.write``."""
    return np.ascontiguousarray(np.asarray(m, np.float32).T).tobytes()


def look_at(eye, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """World-to-view matrix (camera looks down its -Z axis)."""
    eye = np.asarray(eye, np.float64)
    f = np.asarray(target, np.float64) - eye
    f /= max(np.linalg.norm(f), 1e-12)
    up = np.asarray(up, np.float64)
    s = np.cross(f, up)
    if np.linalg.norm(s) < 1e-9:  # looking straight along up: pick any side vector
        s = np.cross(f, np.array([0.0, 0.0, -1.0]))
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m.astype(np.float32)


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL clip-space projection (NDC z in [-1, 1])."""
    f = 1.0 / math.tan(math.radians(fov_y_deg) / 2.0)
    m = np.zeros((4, 4), np.float64)
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m.astype(np.float32)


def orthographic(half_w: float, half_h: float, near: float, far: float) -> np.ndarray:
    """Symmetric orthographic projection (used for the light)."""
    m = np.eye(4, dtype=np.float64)
    m[0, 0] = 1.0 / half_w
    m[1, 1] = 1.0 / half_h
    m[2, 2] = -2.0 / (far - near)
    m[2, 3] = -(far + near) / (far - near)
    return m.astype(np.float32)


@dataclass
class OrbitCamera:
    """Orbit around ``target``; yaw 0 puts the eye on +Z, pitch > 0 looks down from above."""

    target: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.9, 0.0], np.float32))
    yaw_deg: float = 30.0
    pitch_deg: float = 15.0
    distance: float = 4.0
    fov_deg: float = 45.0
    near: float = 0.05
    far: float = 200.0

    def __post_init__(self) -> None:
        self.target = np.asarray(self.target, np.float32).reshape(3).copy()
        self.pitch_deg = float(np.clip(self.pitch_deg, -PITCH_LIMIT_DEG, PITCH_LIMIT_DEG))

    # -- geometry -------------------------------------------------------------
    def forward(self) -> np.ndarray:
        """Unit vector from the eye towards the target."""
        yaw, pitch = math.radians(self.yaw_deg), math.radians(self.pitch_deg)
        back = np.array([math.cos(pitch) * math.sin(yaw), math.sin(pitch), math.cos(pitch) * math.cos(yaw)])
        return (-back).astype(np.float32)

    def eye(self) -> np.ndarray:
        return (self.target - self.forward() * self.distance).astype(np.float32)

    def right_up(self) -> tuple[np.ndarray, np.ndarray]:
        """Camera right and up unit vectors in world space."""
        v = self.view_matrix()
        return v[0, :3].copy(), v[1, :3].copy()

    def view_matrix(self) -> np.ndarray:
        return look_at(self.eye(), self.target)

    def projection_matrix(self, aspect: float) -> np.ndarray:
        return perspective(self.fov_deg, float(aspect), self.near, self.far)

    def view_projection(self, aspect: float) -> np.ndarray:
        return (self.projection_matrix(aspect) @ self.view_matrix()).astype(np.float32)

    def inverse_view_projection(self, aspect: float) -> np.ndarray:
        """inv(P @ V) in closed form (no LAPACK call per frame)."""
        v = self.view_matrix().astype(np.float64)
        p = self.projection_matrix(aspect).astype(np.float64)
        inv_v = np.eye(4)
        inv_v[:3, :3] = v[:3, :3].T
        inv_v[:3, 3] = -v[:3, :3].T @ v[:3, 3]
        inv_p = np.zeros((4, 4))
        inv_p[0, 0], inv_p[1, 1] = 1.0 / p[0, 0], 1.0 / p[1, 1]
        inv_p[2, 3], inv_p[3, 2], inv_p[3, 3] = -1.0, 1.0 / p[2, 3], p[2, 2] / p[2, 3]
        return (inv_v @ inv_p).astype(np.float32)

    # -- interaction ------------------------------------------------------------
    def rotate(self, dx: float, dy: float) -> None:
        """Turntable: ``dx`` degrees of yaw, ``dy`` degrees of pitch (clamped to +-89)."""
        self.yaw_deg = float((self.yaw_deg + dx + 180.0) % 360.0 - 180.0)
        self.pitch_deg = float(np.clip(self.pitch_deg + dy, -PITCH_LIMIT_DEG, PITCH_LIMIT_DEG))

    def pan(self, dx: float, dy: float) -> None:
        """Move the target in the view plane; ``dx, dy`` are fractions of the view height
        (so a drag of the full window height moves the scene by the visible height)."""
        right, up = self.right_up()
        visible_h = 2.0 * self.distance * math.tan(math.radians(self.fov_deg) / 2.0)
        self.target = (self.target + (-right * dx + up * dy) * visible_h).astype(np.float32)

    def zoom(self, steps: float, factor: float = 0.9) -> None:
        """Positive steps move closer (distance *= factor**steps)."""
        self.distance = float(np.clip(self.distance * factor**steps, 0.05, 0.45 * self.far))

    def frame(self, points: np.ndarray, aspect: float = 16.0 / 9.0, margin: float = 1.1) -> None:
        """Keep yaw and pitch; place the eye so that every point (N, 3) projects inside the view
        shrunk by ``margin``, as close as that allows and with equal room left and right, above and
        below; the target goes to the depth of the points' bounding-box centre."""
        pts = np.asarray(points, np.float64).reshape(-1, 3)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts) == 0:
            return
        right, up = (v.astype(np.float64) for v in self.right_up())
        fwd = self.forward().astype(np.float64)
        tan_v = math.tan(math.radians(self.fov_deg) / 2.0) / margin
        tan_h = tan_v * float(aspect)
        z = pts @ fwd

        def tightest(s, t):
            """Eye offset along one screen axis and the furthest-forward eye depth that sees every
            point: |s - e| <= t (z - ez) bounds the eye by one line per side; they meet there."""
            hi, lo = float(np.max(s - t * z)), float(np.max(-s - t * z))
            return (hi - lo) / 2.0, -(hi + lo) / (2.0 * t)

        ex, ez_h = tightest(pts @ right, tan_h)
        ey, ez_v = tightest(pts @ up, tan_v)
        ez = min(ez_h, ez_v, float(z.min()) - 2.0 * self.near)  # every point well in front of the eye
        eye = right * ex + up * ey + fwd * ez
        depth = float(((pts.min(0) + pts.max(0)) / 2.0 - eye) @ fwd)
        if depth < 0.3:  # (nearly) a single point: back off a little
            eye, depth = eye - fwd * (0.3 - depth), 0.3
        self.distance = depth
        self.target = (eye + fwd * depth).astype(np.float32)
        self.far = max(self.far, self.distance * 4.0 + 50.0)

    # -- state ------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "target": [float(x) for x in self.target],
            "yaw_deg": float(self.yaw_deg),
            "pitch_deg": float(self.pitch_deg),
            "distance": float(self.distance),
            "fov_deg": float(self.fov_deg),
            "near": float(self.near),
            "far": float(self.far),
        }

    @classmethod
    def from_dict(cls, d: dict) -> "OrbitCamera":
        known = {k: d[k] for k in ("target", "yaw_deg", "pitch_deg", "distance", "fov_deg", "near", "far") if k in d}
        return cls(**known)
