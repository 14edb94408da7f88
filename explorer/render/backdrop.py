"""Sky gradient, grid ground plane, ground decals (contact discs, selection rings) and root trails."""

from __future__ import annotations

import moderngl
import numpy as np

from .programs import DynamicBuffer, set_uniforms

DECAL_DISC, DECAL_RING = 0.0, 1.0
TRAIL_Y = 0.003
GROUND_CELLS = 40
CACHE_TEXTURE_UNIT = 2


def ground_grid(cells: int) -> tuple[np.ndarray, np.ndarray]:
    """(cells+1)^2 vertices on [-1, 1]^2 and CCW-from-above triangle indices."""
    t = np.linspace(-1.0, 1.0, cells + 1, dtype=np.float32)
    x, z = np.meshgrid(t, t, indexing="ij")  # vertex (i, k) at index i * (cells + 1) + k
    verts = np.stack([x.ravel(), z.ravel()], -1)
    i, k = np.meshgrid(np.arange(cells), np.arange(cells), indexing="ij")
    a = (i * (cells + 1) + k).ravel()
    b, c, d = a + 1, a + cells + 1, a + cells + 2  # b: +z, c: +x
    idx = np.concatenate([np.stack([a, b, c], -1), np.stack([c, b, d], -1)]).astype(np.uint32)
    return verts, idx


def trail_ribbons(trail: np.ndarray, colors: np.ndarray, width: float = 0.035) -> np.ndarray:
    """Flat ribbons on the ground along polylines trail (N, K, 3); colors (N, 4).

    Returns (N * (K - 1) * 6, 7) float32 triangle vertices (xyz + rgba); older points fade out."""
    trail = np.asarray(trail, np.float32)
    n, k = trail.shape[:2]
    if k < 2:
        return np.zeros((0, 7), np.float32)
    p = trail.copy()
    p[..., 1] = TRAIL_Y
    seg = p[:, 1:] - p[:, :-1]
    side = np.stack([-seg[..., 2], np.zeros_like(seg[..., 0]), seg[..., 0]], -1)
    side /= np.maximum(np.linalg.norm(side, axis=-1, keepdims=True), 1e-6)
    side *= width / 2.0
    a0, a1 = p[:, :-1] - side, p[:, :-1] + side
    b0, b1 = p[:, 1:] - side, p[:, 1:] + side
    pos = np.stack([a0, b0, b1, a0, b1, a1], 2)  # (N, K-1, 6, 3)
    age = np.linspace(0.15, 1.0, k, dtype=np.float32)
    alpha = np.stack([age[:-1], age[1:], age[1:], age[:-1], age[1:], age[:-1]], -1)  # (K-1, 6)
    col = np.broadcast_to(np.asarray(colors, np.float32)[:, None, None, :], (n, k - 1, 6, 4)).copy()
    col[..., 3] *= alpha[None]
    return np.concatenate([pos, col], -1).reshape(-1, 7).astype(np.float32)


class Backdrop:
    def __init__(self, ctx, programs: dict):
        self.ctx = ctx
        self.programs = programs  # 'sky', 'ground', 'decal', 'flat'
        self.sky_vao = ctx.vertex_array(programs["sky"], [])
        quad = np.array([[-1, -1], [-1, 1], [1, -1], [1, 1]], np.float32)  # CCW seen from above (+Y)
        self.quad = ctx.buffer(quad.tobytes())
        grid, idx = ground_grid(GROUND_CELLS)
        self.grid_vbo, self.grid_ibo = ctx.buffer(grid.tobytes()), ctx.buffer(idx.tobytes())
        self.ground_vao = ctx.vertex_array(
            programs["ground"], [(self.grid_vbo, "2f", "in_xz")], index_buffer=self.grid_ibo, index_element_size=4
        )
        self.footprint = ctx.buffer(reserve=8 * 64, dynamic=True)  # receiver polygon (world xz), <= 64 points
        self.receiver_vao = ctx.vertex_array(programs["ground_shadow"], [(self.footprint, "2f", "in_xz")])
        self.cached_receiver_vao = ctx.vertex_array(programs["ground_shadow_cached"], [(self.footprint, "2f", "in_xz")])
        self.cached_ground_vao = ctx.vertex_array(
            programs["ground_cached"], [(self.grid_vbo, "2f", "in_xz")], index_buffer=self.grid_ibo, index_element_size=4
        )
        self.cached_sky_vao = ctx.vertex_array(programs["sky_cached"], [])
        self.decals = DynamicBuffer(ctx)
        self.trails = DynamicBuffer(ctx)
        self._decal_vao = self._trail_vao = None
        self._decal_gen = self._trail_gen = -1
        self.n_decals = self.n_trail_vertices = 0

    def draw_sky(self, cached=None) -> None:
        """Draw after every opaque surface: the triangle sits at depth 1.0, so early depth testing
        skips the pixels already covered (llvmpipe shades only the visible sky).
        ``cached``: a colour texture from ``BackgroundCache`` to replay instead of shading."""
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.ctx.depth_func = "<="
        if cached is None:
            self.sky_vao.render(moderngl.TRIANGLES, vertices=3)
        else:
            cached.use(location=CACHE_TEXTURE_UNIT)
            set_uniforms(self.programs["sky_cached"], u_cache=CACHE_TEXTURE_UNIT)
            self.cached_sky_vao.render(moderngl.TRIANGLES, vertices=3)
        self.ctx.depth_func = "<"

    def draw_ground(self, center_xz, extent: float, cached=None) -> None:
        rect = np.array([center_xz[0], center_xz[1], extent, extent], np.float32)
        if cached is None:
            set_uniforms(self.programs["ground"], u_rect=rect)
            self.ground_vao.render(moderngl.TRIANGLES)
        else:
            cached.use(location=CACHE_TEXTURE_UNIT)
            set_uniforms(self.programs["ground_cached"], u_rect=rect, u_cache=CACHE_TEXTURE_UNIT)
            self.cached_ground_vao.render(moderngl.TRIANGLES)

    def draw_ground_shadow(self, polygon, cached=None) -> None:
        """Shadowed ground inside the convex ``polygon`` (K, 2) of world (x, z) points.

        Without ``cached``: call after the ground; multiplies the shadow on.  With ``cached`` (the
        BackgroundCache texture): call before the ground; writes shadowed cached colour + depth."""
        poly = np.ascontiguousarray(np.asarray(polygon, np.float32)[:64])
        if len(poly) < 3:
            return
        self.footprint.orphan()
        self.footprint.write(poly.tobytes())
        rect = np.array([0.0, 0.0, 1.0, 1.0], np.float32)  # in_xz already holds world x, z
        n = len(poly)
        ctx = self.ctx
        if cached is not None:
            cached.use(location=CACHE_TEXTURE_UNIT)
            set_uniforms(self.programs["ground_shadow_cached"], u_rect=rect, u_cache=CACHE_TEXTURE_UNIT)
            ctx.polygon_offset = (-1.0, -4.0)  # in front of the ground drawn next, which then fails '<'
            self.cached_receiver_vao.render(moderngl.TRIANGLE_FAN, vertices=n)
            ctx.polygon_offset = (0.0, 0.0)
            return
        set_uniforms(self.programs["ground_shadow"], u_rect=rect)
        ctx.enable(moderngl.BLEND)
        ctx.blend_func = moderngl.DST_COLOR, moderngl.ZERO
        ctx.depth_func = "<="
        ctx.polygon_offset = (-1.0, -4.0)
        fbo = ctx.fbo
        fbo.depth_mask = False
        self.receiver_vao.render(moderngl.TRIANGLE_FAN, vertices=n)
        fbo.depth_mask = True
        ctx.polygon_offset = (0.0, 0.0)
        ctx.depth_func = "<"
        ctx.disable(moderngl.BLEND)

    def set_overlays(self, decals: np.ndarray, trail_vertices: np.ndarray) -> None:
        """decals (K, 8): x, z, radius, kind, rgba; trail_vertices (M, 7) from ``trail_ribbons``."""
        self.decals.write(decals)
        self.n_decals = len(decals)
        self.trails.write(trail_vertices)
        self.n_trail_vertices = len(trail_vertices)
        if self._decal_gen != self.decals.generation:
            if self._decal_vao is not None:
                self._decal_vao.release()
            self._decal_vao = self.ctx.vertex_array(
                self.programs["decal"], [(self.quad, "2f", "in_corner"), (self.decals.buffer, "4f 4f/i", "in_decal", "in_color")]
            )
            self._decal_gen = self.decals.generation
        if self._trail_gen != self.trails.generation:
            if self._trail_vao is not None:
                self._trail_vao.release()
            self._trail_vao = self.ctx.vertex_array(
                self.programs["flat"], [(self.trails.buffer, "3f 4f", "in_position", "in_color")]
            )
            self._trail_gen = self.trails.generation

    def draw_overlays(self) -> None:
        """Alpha-blended, depth-tested, no depth writes (call after the ground)."""
        if self.n_decals == 0 and self.n_trail_vertices == 0:
            return
        fbo = self.ctx.fbo
        self.ctx.enable(moderngl.BLEND)
        self.ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
        fbo.depth_mask = False
        if self.n_trail_vertices:
            self._trail_vao.render(moderngl.TRIANGLES, vertices=self.n_trail_vertices)
        if self.n_decals:
            self._decal_vao.render(moderngl.TRIANGLE_STRIP, vertices=4, instances=self.n_decals)
        fbo.depth_mask = True
        self.ctx.disable(moderngl.BLEND)

    def release(self) -> None:
        for obj in (self.footprint, self.sky_vao, self.ground_vao, self.receiver_vao, self.cached_receiver_vao, self.cached_ground_vao, self.cached_sky_vao,
                    self._decal_vao, self._trail_vao,
                    self.quad, self.grid_vbo, self.grid_ibo):
            if obj is not None:
                obj.release()
        self.decals.release()
        self.trails.release()


class BackgroundCache:
    """Sky + ground (colour and depth) rendered once per camera/size and reused every frame.

    ``blit_into`` copies colour + depth into the target with one framebuffer blit (the cheapest on
    llvmpipe).  Where a target refuses the blit (a window framebuffer with other formats), the caller
    falls back to *replay*: drawing the ground quad and sky triangle again with a one-texel-fetch shader
    on ``texture`` (the ground geometry keeps depth right)."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.texture = self._depth = self.fbo = None
        self.size = None
        self.key = None
        self._ok: set[int] = set()
        self._bad: set[int] = set()

    def prepare(self, key, width: int, height: int, draw_fn, target) -> None:
        """Re-render the cache with ``draw_fn`` when ``key`` (camera, size, look) changed."""
        if self.size != (width, height):
            self.release()
            self.texture = self.ctx.texture((width, height), 4)
            self.texture.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._depth = self.ctx.depth_renderbuffer((width, height))
            self.fbo = self.ctx.framebuffer([self.texture], self._depth)
            self.size, self.key = (width, height), None
        if self.key != key:
            self.fbo.use()
            self.ctx.viewport = (0, 0, width, height)
            self.ctx.clear(0.0, 0.0, 0.0, 1.0, depth=1.0)
            draw_fn(None)
            self.key = key
            target.use()
            self.ctx.viewport = (0, 0, width, height)

    def blit_into(self, target) -> bool:
        """Copy colour + depth into ``target``; False when this target cannot take the blit."""
        if target.glo in self._bad:
            return False
        first = target.glo not in self._ok
        if first:
            _ = self.ctx.error  # clear a stale error flag so the check below is about the blit
        self.ctx.copy_framebuffer(target, self.fbo)
        if first:
            if self.ctx.error != "GL_NO_ERROR":
                self._bad.add(target.glo)
                return False
            self._ok.add(target.glo)
        return True

    def invalidate(self) -> None:
        self.key = None

    def release(self) -> None:
        for obj in (self.fbo, self.texture, self._depth):
            if obj is not None:
                obj.release()
        self.texture = self._depth = self.fbo = None
        self.size = self.key = None
