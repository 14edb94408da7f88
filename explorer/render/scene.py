"""Scene rendering into the currently bound framebuffer: sky, grid ground, shadowed characters.

Per ``draw``: (1) shadow depth pass from the light (characters only); (2) the sky + ground, cached
per camera and blitted (colour and depth) into the target; (3) the characters, one instanced draw
for the whole crowd; (4) the ground shadow over the casters' footprint; (5) ground overlays (root
trails, contact discs, selection ring); (6) semi-transparent ghost skeletons; (7) overlay sticks, drawn
over everything (an imported original on its reconstruction).

Fragment shading and pipeline stalls dominate on llvmpipe, so: resources written every frame are
ring-buffered or orphaned, the shadow map's size follows the scene, distant characters use
low-poly meshes and a 1-tap shadow lookup, and big skinned crowds cast stick-proxy shadows.
"""

from __future__ import annotations

import moderngl
import numpy as np

from .backdrop import DECAL_DISC, DECAL_RING, Backdrop, BackgroundCache, trail_ribbons
from .batches import SkinnedBatch, StickBatch
from .frame import PALETTE, Look, SceneFrame, SkeletonAssets
from .programs import SHADER_DIR, load_program, set_uniforms
from .shadow import SHADOW_TEXTURE_UNIT, ShadowMap

__all__ = ["PALETTE", "Look", "SceneFrame", "SceneRenderer"]
FAR_SHADOW_SIZE = 512


class SceneRenderer:
    """Draws ``SceneFrame``s into whatever framebuffer is bound (window or ``OffscreenTarget``)."""

    def __init__(self, ctx, shader_dir=None, shadow_size: int = 1024, shadows: bool = True,
                 look: Look | None = None, shadow_proxy_vertices: int = 20_000, far_pixels: float = 150.0):
        self.ctx = ctx
        self.look = look or Look()
        self.shadows = shadows
        self.shadow_proxy_vertices = shadow_proxy_vertices  # above this, skinned crowds cast stick shadows
        self.far_pixels = far_pixels  # a 1.7 m figure shorter than this on screen gets the low-poly LOD
        self.cache_background = True  # reuse sky + ground while the camera and size stay the same
        d = shader_dir or SHADER_DIR
        recv = ["SHADOW_RECEIVER", "SHADOW_1TAP"]
        self.programs = {
            "sky": load_program(ctx, d, "sky.vert", "sky.frag"),
            "ground": load_program(ctx, d, "ground.vert", "ground.frag"),
            "ground_shadow": load_program(ctx, d, "ground.vert", "ground_shadow.frag", recv),
            "ground_shadow_cached": load_program(ctx, d, "ground.vert", "ground_shadow.frag", recv + ["CACHED"]),
            "ground_cached": load_program(ctx, d, "ground.vert", "cached.frag"),
            "sky_cached": load_program(ctx, d, "sky.vert", "cached.frag"),
            "decal": load_program(ctx, d, "decal.vert", "decal.frag"),
            "flat": load_program(ctx, d, "flat.vert", "flat.frag"),
        }
        for shape in ("stick", "skinned"):
            self.programs[shape] = load_program(ctx, d, f"{shape}.vert", "character.frag")
            self.programs[shape + "_far"] = load_program(ctx, d, f"{shape}.vert", "character.frag", ["SHADOW_1TAP"])
            self.programs[shape + "_shadow"] = load_program(ctx, d, f"{shape}.vert", "depth.frag", ["SHADOW_PASS"])
        self.shadow_map = ShadowMap(ctx, shadow_size)  # shadow_size = the largest map
        self.backdrop = Backdrop(ctx, self.programs)
        self.background = BackgroundCache(ctx)
        self.sticks = StickBatch(ctx, self.programs)
        self.ghosts = StickBatch(ctx, self.programs)
        self.on_top = StickBatch(ctx, self.programs)
        self.proxy = StickBatch(ctx, self.programs)
        self.skinned = SkinnedBatch(ctx, self.programs)
        self._assets: SkeletonAssets | None = None
        self._skinned_meshes = None
        self._footprint = None
        self.last_stats: dict = {}

    # ------------------------------------------------------------------ per-frame data
    def _overlays(self, frame: SceneFrame, joints: np.ndarray, rgba: np.ndarray, flags: np.ndarray):
        """Contact weights -> tinted foot joints, foot data for the skinned shader, ground decals."""
        lk, n = self.look, len(joints)
        decals, feet, joint_colors = [], np.zeros((n, 2, 4), np.float32), None
        if frame.contacts is not None and frame.foot_joints is not None and n:
            fj = np.asarray(frame.foot_joints, np.int64)[:2]
            c = np.clip(np.asarray(frame.contacts, np.float32).reshape(n, -1)[:, : len(fj)], 0, 1)
            feet[:, : len(fj), :3] = joints[:, fj]
            feet[:, : len(fj), 3] = c
            joint_colors = np.repeat(rgba[:, None, :], joints.shape[1], 1)
            joint_colors[:, fj] += (np.array([*lk.contact, 1.0], np.float32) - joint_colors[:, fj]) * c[..., None]
            on = c > 0.05
            fp = joints[:, fj][on]
            decals.append(np.column_stack([fp[:, 0], fp[:, 2], np.full(len(fp), lk.contact_radius),
                                           np.full(len(fp), DECAL_DISC), np.tile(lk.contact, (len(fp), 1)),
                                           0.85 * c[on]]))  # fmt: skip
        if flags.any():
            root = joints[int(np.argmax(flags))].mean(0)
            decals.append(np.array([[root[0], root[2], 0.5, DECAL_RING, *lk.select, 0.9]]))
        trail = np.zeros((0, 7), np.float32)
        if frame.trail is not None and n:
            trail = trail_ribbons(np.asarray(frame.trail, np.float32).reshape(n, -1, 3), rgba * [1, 1, 1, 0.8])
        decals = np.concatenate(decals).astype(np.float32) if decals else np.zeros((0, 8), np.float32)
        self.backdrop.set_overlays(decals, trail)
        return feet, joint_colors

    def _update_characters(self, frame, assets, joints, rgba, flags, feet, joint_colors, far) -> bool:
        """Upload this frame's poses; returns whether the skinned crowd casts proxy shadows."""
        lk = self.look
        if frame.style == "stick":
            self.sticks.update(assets.layout, joints, rgba, flags, lk.bone_radius, assets.joint_radius,
                               assets.joint_mask, joint_colors)  # fmt: skip
            return False
        meshes = assets.mannequins()
        if self._skinned_meshes is not meshes:
            self.skinned.set_meshes(meshes, assets.rest)
            self._skinned_meshes = meshes
        self.skinned.update(joints, rgba, flags, feet)
        use_proxy = self.shadows and len(joints) * meshes[1].n_vertices > self.shadow_proxy_vertices
        if use_proxy:
            self.proxy.update(assets.layout, joints, rgba, flags, meshes[0].bone_radius, assets.proxy_joint_radius,
                              assets.joint_mask)  # fmt: skip
        return use_proxy

    def _shadow_pass(self, frame, joints: np.ndarray, use_proxy: bool, far: bool) -> None:
        pts = joints.reshape(-1, 3)
        lo, hi = pts.min(0) - 0.2, pts.max(0) + 0.2
        lo[1] = min(lo[1], 0.0)
        sm = self.shadow_map
        sm.fit(lo, hi, max_size=FAR_SHADOW_SIZE if far else None)  # distant figures need no fine texels
        self._footprint = sm.ground_footprint(lo, hi)
        sm.begin()
        for key in ("stick_shadow", "skinned_shadow"):
            set_uniforms(self.programs[key], u_light_vp=sm.light_vp)
        if frame.style == "stick":
            self.sticks.draw(shadow=True)
        elif use_proxy:
            self.proxy.draw(shadow=True)
        else:
            self.skinned.draw(shadow=True, lod=1 if far else 0)  # same surface as the main pass: no acne
        sm.end()

    def _common_uniforms(self, camera, aspect: float) -> None:
        lk, sm = self.look, self.shadow_map
        dist = float(camera.distance)
        fog_end = min(max(60.0, 8.0 * dist), 0.9 * camera.far)
        self._ground_extent = fog_end * 1.1
        self._ground_center = camera.target[[0, 2]].copy()
        sun = np.array(lk.light_color, np.float32)
        f32 = lambda v: np.asarray(v, np.float32)  # noqa: E731
        common = dict(
            u_view_proj=camera.view_projection(aspect), u_inv_view_proj=camera.inverse_view_projection(aspect),
            u_light_vp=sm.light_vp, u_light_dir=sm.light_dir, u_eye=camera.eye(), u_light_color=sun,
            u_ambient_sky=f32(lk.ambient_sky), u_ambient_ground=f32(lk.ambient_ground),
            u_shadow_map=SHADOW_TEXTURE_UNIT, u_shadow_on=1.0 if self.shadows else 0.0, u_shadow_texel=f32(sm.texel),
            u_normal_bias=1.5 * sm.texel_world, u_select_color=f32(lk.select) * 0.6, u_contact_color=f32(lk.contact),
            u_horizon_color=f32(lk.horizon), u_zenith_color=f32(lk.zenith), u_ground_color=f32(lk.ground),
            u_grid_color=f32(lk.grid), u_shadow_strength=0.65,
            u_ground_light=f32(lk.ambient_sky) + sun * max(float(sm.light_dir[1]), 0.0),
            u_fog=f32([min(max(25.0, 3.0 * dist), 0.5 * fog_end), fog_end]),
            u_grid_fade=f32([1.5 * dist + 5.0, 4.0 * dist + 15.0]),
        )  # fmt: skip
        for prog in self.programs.values():
            set_uniforms(prog, **common)

    # ------------------------------------------------------------------ main entry
    def draw(self, frame: SceneFrame, camera, width: int, height: int) -> None:
        """Render ``frame`` seen by ``camera`` into the bound framebuffer (viewport 0, 0, width, height)."""
        ctx, lk = self.ctx, self.look
        width, height = int(width), int(height)
        target = ctx.fbo if ctx.fbo is not None else ctx.detect_framebuffer()
        joints, ghost, overlay = frame.checked_joints(), frame.checked_ghost(), frame.checked_overlay()
        n = len(joints)
        rgba = frame.rgba()
        flags = np.zeros(n, np.float32)
        if frame.selected is not None and 0 <= int(frame.selected) < n:
            flags[int(frame.selected)] = 1.0
        feet, joint_colors = self._overlays(frame, joints, rgba, flags)
        focal_px = height / (2.0 * np.tan(np.radians(camera.fov_deg) / 2.0))
        far = 1.7 * focal_px / max(float(camera.distance), 1e-3) < self.far_pixels
        use_proxy, shadows = False, self.shadows and n > 0
        if n or len(ghost) or len(overlay):
            poses = joints if n else (ghost if len(ghost) else overlay)
            assets = self._assets = SkeletonAssets.for_frame(self._assets, frame, poses, lk)
            if n:
                use_proxy = self._update_characters(frame, assets, joints, rgba, flags, feet, joint_colors, far)
            if len(ghost):
                g = np.tile(np.array(lk.ghost, np.float32), (len(ghost), 1))
                self.ghosts.update(assets.layout, ghost, g, np.zeros(len(ghost), np.float32), lk.bone_radius,
                                   assets.joint_radius, assets.joint_mask)  # fmt: skip
            if len(overlay):
                c = np.tile(np.array([*lk.overlay, 1.0], np.float32), (len(overlay), 1))
                self.on_top.update(assets.layout, overlay, c, np.zeros(len(overlay), np.float32), lk.bone_radius,
                                   assets.joint_radius, assets.joint_mask)  # fmt: skip
        ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        if shadows:
            self._shadow_pass(frame, joints, use_proxy, far)

        # main pass
        target.use()
        ctx.viewport = (0, 0, width, height)
        self._common_uniforms(camera, width / max(height, 1))
        self.shadow_map.bind_texture()
        cached, blitted = None, False
        if self.cache_background:
            key = (width, height, tuple(camera.target.tolist()), camera.yaw_deg, camera.pitch_deg, camera.distance,
                   camera.fov_deg, camera.near, camera.far, tuple(vars(lk).values()))
            self.background.prepare(key, width, height, self._draw_backdrop, target)
            blitted = self.background.blit_into(target)
            cached = None if blitted else self.background.texture
        if not blitted:  # opaque front to back (characters, ground, sky at depth 1) so early-z saves shading
            ctx.clear(*lk.horizon, 1.0, depth=1.0)
        ctx.enable(moderngl.CULL_FACE)
        if n and frame.style == "stick":
            self.sticks.draw(far=far)
        elif n:
            self.skinned.draw(lod=1 if far else 0)
        ctx.disable(moderngl.CULL_FACE)
        if shadows and cached is not None:
            self.backdrop.draw_ground_shadow(self._footprint, cached=cached)
        if not blitted:
            self._draw_backdrop(cached)
        if shadows and cached is None:
            self.backdrop.draw_ground_shadow(self._footprint)
        self.backdrop.draw_overlays()
        if len(ghost):
            ctx.enable(moderngl.BLEND | moderngl.CULL_FACE)
            ctx.blend_func = moderngl.SRC_ALPHA, moderngl.ONE_MINUS_SRC_ALPHA
            target.depth_mask = False
            self.ghosts.draw(far=far)
            target.depth_mask = True
            ctx.disable(moderngl.BLEND | moderngl.CULL_FACE)
        if len(overlay):
            self._draw_on_top(target, far)
        self.last_stats = {"characters": n, "ghosts": len(ghost), "overlays": len(overlay), "style": frame.style,
                           "far_lod": far, "shadow_proxy": use_proxy,
                           "background": "blit" if blitted else ("replay" if cached else "drawn")}

    def _draw_on_top(self, target, far: bool) -> None:
        """The overlay sticks, unshadowed, over everything drawn so far: the depth buffer is cleared
        (the colours kept), so only they hide one another."""
        ctx = self.ctx
        viewport = ctx.viewport
        target.color_mask = (False, False, False, False)
        target.clear(depth=1.0)
        target.color_mask = (True, True, True, True)
        target.use()  # (moderngl applies the restored colour mask when the framebuffer is bound)
        ctx.viewport = viewport
        prog = self.programs["stick_far" if far else "stick"]
        set_uniforms(prog, u_shadow_on=0.0)
        ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        self.on_top.draw(far=far)
        ctx.disable(moderngl.CULL_FACE)
        set_uniforms(prog, u_shadow_on=1.0 if self.shadows else 0.0)

    def _draw_backdrop(self, cached=None) -> None:
        """Ground then sky (the sky only fills pixels still at depth 1); ``cached`` replays colours."""
        self.ctx.disable(moderngl.CULL_FACE)
        self.backdrop.draw_ground(self._ground_center, self._ground_extent, cached)
        self.backdrop.draw_sky(cached)

    def release(self) -> None:
        for obj in (self.background, self.sticks, self.ghosts, self.on_top, self.proxy, self.skinned, self.backdrop,
                    self.shadow_map):
            obj.release()
        for prog in self.programs.values():
            prog.release()
