"""Directional-light shadow map: a depth texture (hardware compare -> PCF) fitted to the casters."""

from __future__ import annotations

import moderngl
import numpy as np

from .camera import look_at, orthographic

SHADOW_TEXTURE_UNIT = 0
DEFAULT_LIGHT_DIR = (0.45, 1.0, 0.55)  # towards the light: high sun from the front-right


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Monotone-chain convex hull of a few 2-D points (drawn as a fan with culling off)."""
    pts = sorted(set(map(tuple, np.round(np.asarray(points, np.float64), 6))))
    if len(pts) < 3:
        return np.asarray(pts, np.float32)

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]

    return np.asarray(half(pts) + half(pts[::-1]), np.float32)


class ShadowMap:
    """The map's resolution follows the fitted frustum: about ``texel_m`` metres per texel, between
    256² and ``max_size``² (a close-up of one character needs no 1024² map: the depth pass would
    rasterise half a million texels on llvmpipe)."""

    def __init__(self, ctx, max_size: int = 1024, light_dir=DEFAULT_LIGHT_DIR, texel_m: float = 0.008):
        self.ctx = ctx
        self.max_size = int(max_size)
        self.texel_m = float(texel_m)
        self._maps: dict[int, tuple] = {}
        self.size = 0
        self.texture = self.fbo = None
        self._select(min(256, self.max_size))
        self.light_dir = np.asarray(light_dir, np.float32) / np.linalg.norm(light_dir)
        self.light_vp = np.eye(4, dtype=np.float32)
        self.texel_world = 0.01  # metres per shadow texel after fit()

    def _select(self, size: int) -> None:
        # two maps per size, alternating per frame: the depth pass of frame N+1 must not wait for the
        # main pass of frame N, which still samples the other one
        self._slot = 1 - getattr(self, "_slot", 0)
        key = (size, self._slot)
        if key not in self._maps:
            tex = self.ctx.depth_texture((size, size))
            tex.compare_func = "<="
            tex.filter = (moderngl.LINEAR, moderngl.LINEAR)
            tex.repeat_x = tex.repeat_y = False
            self._maps[key] = (tex, self.ctx.framebuffer(depth_attachment=tex))
        self.size = size
        self.texture, self.fbo = self._maps[key]

    @property
    def texel(self) -> tuple[float, float]:
        return (1.0 / self.size, 1.0 / self.size)

    def fit(self, lo: np.ndarray, hi: np.ndarray, receiver_depth: float = 20.0, max_size: int | None = None) -> None:
        """Aim the light's orthographic frustum at the box [lo, hi] (casters) tightly and pick the map
        size for about ``texel_m`` per texel, at most ``max_size`` (default: the constructor's)."""
        lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
        center = (lo + hi) / 2.0
        radius = float(np.linalg.norm(hi - lo)) / 2.0 + 0.1
        up = (0.0, 1.0, 0.0) if abs(self.light_dir[1]) < 0.99 else (0.0, 0.0, 1.0)
        view = look_at(center + self.light_dir * (radius + 1.0), center, up)
        corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        vc = corners @ view.T.astype(np.float64)
        half_w = max(float(np.abs(vc[:, 0]).max()), 0.1)
        half_h = max(float(np.abs(vc[:, 1]).max()), 0.1)
        depth = -vc[:, 2]
        proj = orthographic(half_w, half_h, max(float(depth.min()) - 0.5, 0.01), float(depth.max()) + receiver_depth)
        self.light_vp = (proj @ view).astype(np.float32)
        extent = 2.0 * max(half_w, half_h)
        cap = self.max_size if max_size is None else min(int(max_size), self.max_size)
        size = 256
        while size < cap and extent / size > self.texel_m:
            size *= 2
        self._select(min(size, cap))
        self.texel_world = extent / self.size

    def ground_footprint(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """(K, 2) convex XZ polygon on y = 0 holding every shadow cast by the box [lo, hi]: the hull
        of its base and of its base shifted along the light."""
        L = self.light_dir
        reach = max(float(hi[1]), 0.0) / max(float(L[1]), 0.05)
        shift = -np.array([L[0], L[2]]) * reach
        base = np.array([[lo[0], lo[2]], [hi[0], lo[2]], [hi[0], hi[2]], [lo[0], hi[2]]])
        return convex_hull(np.concatenate([base, base + shift]))

    def begin(self) -> None:
        self.fbo.use()
        self.ctx.viewport = (0, 0, self.size, self.size)
        self.fbo.clear(depth=1.0)
        self.ctx.polygon_offset = (2.0, 2.0)

    def end(self) -> None:
        self.ctx.polygon_offset = (0.0, 0.0)

    def bind_texture(self) -> None:
        self.texture.use(location=SHADOW_TEXTURE_UNIT)

    def release(self) -> None:
        for tex, fbo in self._maps.values():
            fbo.release()
            tex.release()
        self._maps.clear()
