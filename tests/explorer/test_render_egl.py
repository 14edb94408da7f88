"""Rendering tests on a real EGL context (Mesa llvmpipe; no mocks).

GL tests are marked ``gl`` and skip with the reason only when no EGL context can be created.
Golden images live in ``tests/golden/*.png`` and are compared with a tolerance (mean absolute
difference and fraction of clearly differing pixels); on a mismatch the actual image and an
amplified difference image go to ``tests/explorer/_failures/<name>_{actual,diff}.png``.

Regenerate the goldens after an intended visual change with::

    MODI_UPDATE_GOLDEN=1 pytest tests/explorer/test_render_egl.py
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy import ndimage

from explorer.render import synthetic as S
from explorer.render.camera import OrbitCamera
from explorer.render.errors import RenderError
from explorer.render.mannequin import build_mannequin
from explorer.render.scene import SceneFrame
from explorer.render.skeleton_pose import BoneLayout, bone_frames, rigid_inverse, skinning_matrices

GOLDEN = Path(__file__).resolve().parents[1] / "golden"
FAILURES = Path(__file__).resolve().parent / "_failures"
W, H = 480, 270
WALK = S.synthetic_walk(64)
REST = S.rest_pose()


def scene(joints, style="stick", **kw) -> SceneFrame:
    return SceneFrame(np.asarray(joints, np.float32).reshape(-1, 22, 3), S.PARENTS, style,
                      joint_names=S.JOINT_NAMES, **kw)


def empty(style="stick") -> SceneFrame:
    return SceneFrame(np.zeros((0, 22, 3), np.float32), S.PARENTS, style)


def front_camera(**kw) -> OrbitCamera:
    args = dict(target=np.array([0.0, 0.9, 0.0]), yaw_deg=0.0, pitch_deg=10.0, distance=3.5)
    args.update(kw)
    return OrbitCamera(**args)


def diff_mask(img: np.ndarray, ref: np.ndarray, thr: int = 10) -> np.ndarray:
    return np.abs(img.astype(np.int16) - ref.astype(np.int16)).max(-1) > thr


@pytest.fixture
def no_shadows(headless):
    headless.scene.shadows = False
    yield headless
    headless.scene.shadows = True


# ----------------------------------------------------------------------------- pure numpy parts
def test_camera_frame_fits_points_and_round_trips():
    pts = np.random.default_rng(0).uniform([-3, 0, -2], [4, 2, 5], (200, 3))
    cam = OrbitCamera(yaw_deg=40, pitch_deg=30)
    cam.frame(pts, aspect=16 / 9)
    clip = np.c_[pts, np.ones(len(pts))] @ cam.view_projection(16 / 9).T
    ndc = clip[:, :3] / clip[:, 3:]
    assert np.all(np.abs(ndc[:, :2]) < 1.0) and np.all(clip[:, 3] > 0)
    again = OrbitCamera.from_dict(cam.to_dict())
    assert np.allclose(again.view_matrix(), cam.view_matrix())
    cam.rotate(0, 500)
    assert cam.pitch_deg == pytest.approx(89.0)
    d = cam.distance
    cam.zoom(2)
    assert cam.distance < d
    assert np.allclose(cam.inverse_view_projection(1.5) @ cam.view_projection(1.5), np.eye(4), atol=1e-4)


def test_bone_frames_follow_bones_and_skinning_is_identity_at_rest():
    layout = BoneLayout.from_rest(S.PARENTS, REST)
    f = bone_frames(layout, WALK[:5])
    vec = WALK[:5][:, layout.bones] - WALK[:5][:, layout.bone_parents]
    y_axis = f[..., :3, 1]
    assert np.allclose(y_axis, vec / np.linalg.norm(vec, axis=-1, keepdims=True), atol=1e-5)
    assert np.allclose(f[..., :3, 3], WALK[:5][:, layout.bone_parents], atol=1e-6)
    rest_inv = rigid_inverse(bone_frames(layout, REST[None]))[0]
    assert np.allclose(skinning_matrices(layout, REST[None], rest_inv), np.eye(4), atol=1e-5)
    # a body turned by 90 degrees skins every bone by exactly that turn (no twist)
    c, s = 0.0, 1.0
    turn = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], np.float32)
    m = skinning_matrices(layout, (REST @ turn.T)[None], rest_inv)[0]
    assert np.allclose(m[:, :3, :3], turn, atol=1e-5)


def test_mannequin_is_low_poly_and_weighted():
    mesh = build_mannequin(S.PARENTS, REST, S.JOINT_NAMES)
    assert mesh.n_vertices <= 1500
    assert np.allclose(mesh.weights.sum(1), 1.0)
    assert mesh.bone_ids.min() >= 0 and mesh.bone_ids.max() < mesh.layout.n_bones
    assert (mesh.weights[:, 1] > 0).any()  # some vertices blend with the parent bone
    assert mesh.positions[:, 1].min() > -0.01 and 1.6 < mesh.positions[:, 1].max() < 1.8


# ----------------------------------------------------------------------------- scene on EGL
@pytest.mark.gl
def test_character_is_where_the_camera_puts_it(headless):
    cam = front_camera()
    img = headless.render(scene(REST), cam, (W, H))
    ref = headless.render(empty(), cam, (W, H))
    m = diff_mask(img, ref)
    centre = m[H // 2 - H // 8 : H // 2 + H // 8, W // 2 - W // 24 : W // 2 + W // 24]
    assert centre.mean() > 0.1, "no character pixels in the centre of the view"
    cols = np.nonzero(m[: int(0.75 * H)])[1]  # above the feet: the figure, not its shadow
    assert abs(cols.mean() - W / 2) < 0.03 * W
    assert not m[:, : W // 10].any() and not m[:, -W // 10 :].any(), "far left/right should be empty ground/sky"
    assert not m[: H // 20].any(), "top rows should be sky only"


@pytest.mark.gl
@pytest.mark.parametrize("shift,side", [(1.0, "left"), (-1.0, "right")])
def test_silhouette_moves_against_the_camera_target(no_shadows, shift, side):
    cam = front_camera(target=np.array([shift, 0.9, 0.0]))
    m = diff_mask(no_shadows.render(scene(REST), cam, (W, H)), no_shadows.render(empty(), cam, (W, H)))
    assert m.sum() > 500
    cx = np.nonzero(m)[1].mean()
    assert (cx < 0.4 * W) if side == "left" else (cx > 0.6 * W)


@pytest.mark.gl
def test_stick_and_skinned_differ_substantially(no_shadows):
    cam = front_camera()
    ref = no_shadows.render(empty(), cam, (W, H))
    stick = no_shadows.render(scene(WALK[10]), cam, (W, H))
    skin = no_shadows.render(scene(WALK[10], "skinned"), cam, (W, H))
    ms, mk = diff_mask(stick, ref), diff_mask(skin, ref)
    assert mk.sum() > 1.8 * ms.sum(), "the mannequin should cover much more than the sticks"
    box = ms | mk
    assert np.abs(stick.astype(int) - skin.astype(int))[box].mean() > 25


@pytest.mark.gl
def test_shadow_and_contacts_are_visible(headless):
    cam = front_camera(yaw_deg=30.0, pitch_deg=25.0)
    pose = WALK[20] - WALK[20, :1] * [1, 0, 1]
    lit = headless.render(scene(pose), cam, (W, H))
    headless.scene.shadows = False
    try:
        flat = headless.render(scene(pose), cam, (W, H))
    finally:
        headless.scene.shadows = True
    darker = (flat.astype(int) - lit.astype(int)).mean(-1) > 15
    assert darker.sum() > 300, "no shadow on the ground"
    on = headless.render(scene(pose, contacts=[[1, 1]], foot_joints=S.FOOT_JOINTS), cam, (W, H))
    changed = diff_mask(on, lit, 20)
    rgb = on.astype(int)
    yellow = changed & (rgb[..., 0] > 170) & (rgb[..., 1] > 130) & (rgb[..., 2] < 140)
    assert yellow.sum() > 40, "contact feet should get a yellow highlight"


@pytest.mark.gl
@pytest.mark.parametrize("style", ["stick", "skinned"])
@pytest.mark.parametrize("n", [1, 4, 9])
def test_crowd_from_above_shows_n_silhouettes(no_shadows, style, n):
    joints = S.crowd_frames(WALK, n, 5, spacing=1.5)
    cam = OrbitCamera(yaw_deg=0.0, pitch_deg=89.0)
    cam.frame(joints.reshape(-1, 3), aspect=W / H)
    m = diff_mask(no_shadows.render(scene(joints, style), cam, (W, H)), no_shadows.render(empty(style), cam, (W, H)))
    labels, count = ndimage.label(ndimage.binary_dilation(m), structure=np.ones((3, 3)))
    sizes = np.bincount(labels.ravel())[1:]
    assert (sizes >= 15).sum() == n, f"{(sizes >= 15).sum()} silhouettes for {n} characters"


@pytest.mark.gl
@pytest.mark.parametrize("style", ["stick", "skinned"])
def test_crowd_is_one_instanced_draw_per_pass(headless, monkeypatch, style):
    from explorer.render import batches

    calls = []
    orig = batches._InstancedShape.render
    monkeypatch.setattr(batches._InstancedShape, "render", lambda self, prog, count: (calls.append(count), orig(self, prog, count)))
    headless.render(scene(S.crowd_frames(WALK, 9, 0), style), front_camera(distance=9.0), (W, H))
    assert calls == [9, 9], "expected one shadow-pass and one main-pass draw, each with 9 instances"


@pytest.mark.gl
def test_ghost_selection_and_trail_render(headless):
    cam = front_camera(yaw_deg=30.0, pitch_deg=20.0)
    base = headless.render(scene(WALK[20]), cam, (W, H))
    extra = headless.render(scene(WALK[20], ghost=WALK[28], selected=0, trail=WALK[:21, 0][None]), cam, (W, H))
    assert diff_mask(extra, base).sum() > 1000
    assert headless.scene.last_stats["ghosts"] == 1


def cyan_pixels(img: np.ndarray) -> int:
    """Pixels of the overlay colour (Look.overlay, lit): the sky, ground, palette and ghosts have none."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return int(((r < 90) & (g > 140) & (b > 160)).sum())


@pytest.mark.gl
def test_an_overlaid_original_stays_visible_over_a_skinned_character(no_shadows):
    """The same pose as a semi-transparent ghost all but vanishes inside the mannequin (106 pixels
    change); as the overlay it is drawn on top in cyan (1127 cyan pixels at 480x270)."""
    pose = WALK[20]
    cam = front_camera(target=np.array([pose[0, 0], 0.9, pose[0, 2]]))
    base = no_shadows.render(scene(pose, "skinned"), cam, (W, H))
    ghost = no_shadows.render(scene(pose, "skinned", ghost=pose), cam, (W, H))
    over = no_shadows.render(scene(pose, "skinned", overlay=pose), cam, (W, H))
    assert no_shadows.scene.last_stats["overlays"] == 1 and no_shadows.scene.last_stats["ghosts"] == 0
    assert cyan_pixels(base) == cyan_pixels(ghost) == 0 and diff_mask(ghost, base, 24).sum() < 300
    assert cyan_pixels(over) > 800
    assert cyan_pixels(no_shadows.render(scene(pose, "stick", overlay=pose), cam, (W, H))) > 800


@pytest.mark.gl
def test_no_pass_leaves_a_gl_error(gl_ctx):
    """Every program and level of detail, on a fresh renderer (its vertex arrays are built here).
    Vertex arrays give a program only the attributes it has: moderngl's skip_errors would map a
    missing one to location -1 (gl_InstanceID's) and raise GL_INVALID_VALUE."""
    from explorer.render.batches import program_layout
    from explorer.render.headless import HeadlessRenderer

    r = HeadlessRenderer(gl_ctx)
    try:
        _ = gl_ctx.error  # whatever earlier tests left
        shadow = r.scene.programs["stick_shadow"]
        buf = gl_ctx.buffer(reserve=64)
        assert program_layout(shadow, buf, "3f 3f 1i", "in_position", "in_normal", "in_part") == (
            buf, "3f 3x4 1i", "in_position", "in_part")
        assert program_layout(shadow, buf, "1f/i", "in_flags") is None
        buf.release()
        for style in ("stick", "skinned"):
            one = scene(WALK[20], style, ghost=WALK[28], overlay=WALK[24], trail=WALK[:21, 0][None],
                        contacts=[[1, 0]], foot_joints=S.FOOT_JOINTS, selected=0)
            crowd = scene(S.crowd_frames(WALK, 30, 5), style)
            for frame, cam in ((one, front_camera()), (one, front_camera(distance=30.0)),
                               (crowd, front_camera(distance=20.0))):
                r.render(frame, cam, (W, H))
                assert gl_ctx.error == "GL_NO_ERROR", (style, r.scene.last_stats)
        assert r.scene.last_stats["shadow_proxy"], "the big skinned crowd drew its stick-proxy shadows too"
    finally:
        r.release()


@pytest.mark.gl
def test_bad_frames_raise_render_error(headless):
    with pytest.raises(RenderError):
        headless.render(SceneFrame(np.zeros((1, 5, 3)), S.PARENTS), front_camera(), (64, 64))
    with pytest.raises(RenderError):
        headless.render(scene(REST, style="mesh"), front_camera(), (64, 64))


# ----------------------------------------------------------------------------- golden images
def _compare_golden(name: str, img: np.ndarray, mean_tol: float = 1.5, frac_tol: float = 0.005) -> None:
    path = GOLDEN / f"{name}.png"
    if os.environ.get("MODI_UPDATE_GOLDEN") == "1":
        GOLDEN.mkdir(parents=True, exist_ok=True)
        Image.fromarray(img).save(path)
        return
    assert path.exists(), f"{path} missing; create it with MODI_UPDATE_GOLDEN=1 pytest {__file__}"
    ref = np.asarray(Image.open(path).convert("RGB"))
    assert ref.shape == img.shape, f"{name}: golden is {ref.shape}, rendered {img.shape}"
    d = np.abs(img.astype(np.int16) - ref.astype(np.int16))
    mean, frac = float(d.mean()), float((d.max(-1) > 32).mean())
    if mean > mean_tol or frac > frac_tol:
        FAILURES.mkdir(parents=True, exist_ok=True)
        Image.fromarray(img).save(FAILURES / f"{name}_actual.png")
        Image.fromarray(np.clip(d * 4, 0, 255).astype(np.uint8)).save(FAILURES / f"{name}_diff.png")
        pytest.fail(f"{name}: mean abs diff {mean:.2f} (tol {mean_tol}), {100 * frac:.2f}% pixels differ "
                    f"(tol {100 * frac_tol:.2f}%); see {FAILURES}")


@pytest.mark.gl
@pytest.mark.parametrize("style", ["stick", "skinned"])
def test_golden_single(headless, style):
    pose = WALK[20]
    cam = OrbitCamera(target=np.array([pose[0, 0], 0.9, pose[0, 2]]), yaw_deg=35, pitch_deg=12, distance=3.2)
    frame = scene(pose, style, contacts=S.foot_contacts(pose)[None], foot_joints=S.FOOT_JOINTS, trail=WALK[:21, 0][None])
    _compare_golden(f"{style}_single", headless.render(frame, cam, (320, 180)))


@pytest.mark.gl
def test_golden_crowd(headless):
    joints = S.crowd_frames(WALK, 4, 9)
    cam = OrbitCamera(yaw_deg=30, pitch_deg=25)
    cam.frame(joints.reshape(-1, 3), aspect=320 / 180)
    _compare_golden("skinned_crowd_4", headless.render(scene(joints, "skinned", selected=1), cam, (320, 180)))


# ----------------------------------------------------------------------------- latent map
@pytest.mark.gl
def test_map_draws_points_where_they_are(gl_ctx):
    from explorer.render.map_view import MapRenderer

    m = MapRenderer(gl_ctx, (256, 256))
    g = (np.arange(8) + 0.5) / 8
    pts = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    m.draw(pts, np.tile([1.0, 0.1, 0.1], (64, 1)), size_px=6.0)
    img = m.read()
    red = (img[..., 0] > 150) & (img[..., 1] < 90)
    _, count = ndimage.label(red)
    assert count == 64
    for x, y in pts[[0, 9, 63]]:  # y up: row 0 is y = 1
        assert red[int((1 - y) * 256), int(x * 256)]
    assert not red[0, 0] and not red[128, 128]  # between points: background
    m.draw(pts, np.tile([1.0, 0.1, 0.1], (64, 1)), size_px=6.0, current=(0.5, 0.5), a=(0.25, 0.25), b=(0.75, 0.75),
           path=[(0.1, 0.1), (0.9, 0.9)], highlight=[0, 1])
    img2 = m.read()
    assert img2[128, 128].min() > 200  # the white 'current' marker sits between four points
    m.release()


@pytest.mark.gl
def test_map_golden_10k(gl_ctx):
    from explorer.render.map_view import MapRenderer

    rng = np.random.default_rng(0)
    centres = rng.uniform(0.15, 0.85, (6, 2))
    lab = rng.integers(0, 6, 10_000)
    pts = np.clip(centres[lab] + rng.normal(0, 0.05, (10_000, 2)), 0, 1)
    cols = rng.uniform(0.3, 1.0, (6, 3))[lab]
    m = MapRenderer(gl_ctx, (256, 256))
    m.draw(pts, cols, 3.0, current=(0.5, 0.5), a=(0.2, 0.5), b=(0.8, 0.6))
    _compare_golden("map_10k", m.read())
    m.release()


# ----------------------------------------------------------------------------- files
@pytest.mark.gl
def test_png_written_atomically(headless, tmp_path):
    from explorer.render.headless import render_frame_png

    out = render_frame_png(scene(REST), front_camera(), (160, 90), tmp_path / "f.png", renderer=headless)
    assert Image.open(out).size == (160, 90)
    assert [p.name for p in tmp_path.iterdir()] == ["f.png"]


@pytest.mark.gl
def test_video_writer_even_and_odd_sizes(headless, tmp_path):
    import imageio_ffmpeg

    from explorer.render.headless import VideoWriter

    path = tmp_path / "walk.mp4"
    cam = front_camera()
    with VideoWriter(path, (96, 64), fps=30) as vw:
        for t in range(0, 16, 2):
            vw.write(headless.render(scene(WALK[t] - WALK[t, :1] * [1, 0, 1]), cam, (96, 64)))
    assert path.stat().st_size > 1000
    gen = imageio_ffmpeg.read_frames(str(path))
    meta = next(gen)
    assert tuple(meta["size"]) == (96, 64)
    assert sum(1 for _ in gen) == 8
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.mp4"]
    with pytest.raises(RenderError):
        VideoWriter(tmp_path / "odd.mp4", (97, 64))
    with pytest.raises(ZeroDivisionError):
        with VideoWriter(tmp_path / "broken.mp4", (96, 64)) as vw:
            vw.write(np.zeros((64, 96, 3), np.uint8))
            1 / 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["walk.mp4"], "partial output must be deleted"
