"""Bring your own BVH (import -> W+ -> reconstruction beside the original) and the Edit panel
(direction steps on a W+ slot range, live scores, response curves, directions computed in the
background), through the controller + worker with a real tiny checkpoint and encoder, no window."""
from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from ctl_helpers import settle

from explorer.controller import Controller
from explorer.jobs import Session, make_worker
from explorer.scene_build import build_scene
from explorer.state import ExplorerState, decode_w, load_state
from modi.data.synthetic import walk_text

REPO = Path(__file__).resolve().parents[2]


def make_ctl(ckpt) -> Controller:
    state = ExplorerState()
    state.map.n, state.map.method, state.map.k = 96, "pca", 4
    session = Session(embed_server=False)
    c = Controller(state, make_worker(session))
    c.session = session
    c.load_checkpoint(ckpt)
    settle(c)
    assert c.model_info is not None and c.motion is not None, c.messages
    return c


@pytest.fixture()
def ctl(tiny_ckpt, cache_dir, monkeypatch):
    monkeypatch.delenv("MODI_ENCODER", raising=False)
    c = make_ctl(tiny_ckpt)
    yield c
    c.worker.close()


@pytest.fixture(scope="module")
def edit_ckpt(tiny_ckpt, tmp_path_factory):
    """A private copy of the tiny checkpoint: its directions file is written beside it."""
    d = tmp_path_factory.mktemp("edit_ckpt")
    return shutil.copy(tiny_ckpt, d / "tiny.safetensors")


@pytest.fixture()
def walk(tmp_path):
    p = tmp_path / "my walk.bvh"
    p.write_text(walk_text(n_frames=100, seed=3, turn=0.2))
    return p


def test_version_1_state_files_still_load(tmp_path):
    import json

    d = ExplorerState().to_dict()
    d.pop("imported"), d.pop("edit")
    d["version"] = 1
    (tmp_path / "v1.json").write_text(json.dumps(d))
    s = load_state(tmp_path / "v1.json")
    assert s.imported is None and s.edit.steps == {} and s.version == 2
    bad = dict(ExplorerState().to_dict(), edit={"steps": {"root_speed": "x"}, "slots": None, "selected": None})
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(Exception, match="edit.steps.root_speed"):
        load_state(tmp_path / "bad.json")
    bad = dict(ExplorerState().to_dict(), imported={"path": "a.bvh", "view_mode": "sideways"})
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(Exception, match="imported.view_mode"):
        load_state(tmp_path / "bad.json")


def test_import_a_bvh_with_the_encoder(ctl, walk, tiny_encoder, tmp_path):
    from modi.io.bvh import read_bvh
    from modi.nn.encoder import invert, load_encoder
    from modi.apps.clips import encode_window

    model = ctl.session.model
    ctl.imports.encoder_path = str(tiny_encoder)
    ctl.imports.import_bvh(walk)
    settle(ctl)
    im = ctl.state.imported
    assert im is not None and im.method == "encoder" and im.window_start == 0 and im.view_mode == "side_by_side"
    assert ctl.imports.clip_info.n_frames == 100 and ctl.imports.clip_info.max_start == 36
    # the current latent is the window's W+: the encoder's, refined by the default import steps
    wp = decode_w(ctl.state.latent.w).reshape(model.n_latent, model.latent_dim)
    raw, _, _ = ctl.session.clips.window(model, str(walk), 0)
    enc = load_encoder(tiny_encoder, model)
    np.testing.assert_allclose(wp, encode_window(model, enc, raw), atol=1e-6)
    assert np.abs(wp - invert(model, torch.as_tensor(raw)[None], enc)[0].numpy()).max() > 1e-4
    assert ctl.state.psi == 1.0 and np.array_equal(ctl.motion.w_plus[0], wp)
    # the fit readout: G(W+) against the window
    from modi.apps.inversion import pose_errors
    fit = ctl.imports.last_result.fit
    want_err = pose_errors(model.synthesize_raw(torch.as_tensor(wp)[None]), torch.as_tensor(raw)[None], model.skeleton)
    assert fit["pose_cm"] == pytest.approx(float(want_err["mpjpe_cm"][0]), rel=1e-6)
    assert fit["global_cm"] == pytest.approx(float(want_err["mpjpe_global_cm"][0]), rel=1e-6)
    assert fit["pose_cm"] > 0 and fit["rot_deg"] > 0
    assert fit["frame_cm"].shape == (64,) and fit["frame_cm"].mean() == pytest.approx(fit["pose_cm"], rel=1e-5)
    # reconstruction + the original beside it, both 64 frames, finite
    mo = ctl.motion
    assert mo.roles == ["main", "original"] and mo.joints.shape[:2] == (2, 64) and np.isfinite(mo.joints).all()
    assert mo.positions[1, 0] < mo.positions[0, 0] - 0.5
    frame, _, labels = build_scene(ctl.state, mo, ctl.skeleton)
    assert len(frame.joints) == 2 and frame.ghost is None and {t for _, t in labels} >= {"original", "reconstruction"}
    # marked on the map (its mean W projected among the nearest samples)
    xy = ctl.map_markers()["current"]
    assert xy is not None and all(0 <= v <= 1 for v in xy)
    # another window, then the overlay view
    ctl.imports.set_window(30)
    settle(ctl)
    assert ctl.state.imported.window_start == 30 and ctl.state.imported.w != im.w
    first = mo.joints[1]
    assert not np.allclose(ctl.motion.joints[1], first)
    ctl.imports.set_window(500)  # clipped to the last full window
    settle(ctl)
    assert ctl.state.imported.window_start == 36
    ctl.imports.set_view("overlay")
    settle(ctl)
    assert ctl.motion.roles == ["main", "ghost original"]
    frame, _, _ = build_scene(ctl.state, ctl.motion, ctl.skeleton)
    assert len(frame.joints) == 1 and frame.overlay.shape == (1, len(ctl.skeleton.names), 3) and frame.ghost is None
    # the imported W+ as endpoint A of an interpolation and under a crowd
    ctl.imports.use("A")
    ctl.set_endpoint("B", seed=4)
    ctl.set_view("interp")
    ctl.set_t(0.0)
    settle(ctl)
    np.testing.assert_array_equal(ctl.motion.main_w, decode_w(ctl.state.imported.w).reshape(wp.shape))
    ctl.imports.use()
    ctl.set_crowd(n=4)
    settle(ctl)
    assert ctl.motion.roles[:4] == ["main", "agent", "agent", "agent"] and ctl.motion.roles[-1] == "ghost original"
    # export: the shown (reconstructed) motion as BVH
    ctl.set_crowd(n=1)
    settle(ctl)
    ctl.files.export_bvh(tmp_path / "recon.bvh")
    settle(ctl)
    data = read_bvh(tmp_path / "recon.bvh")
    assert data.num_frames == 64 and np.isfinite(data.motion).all(), ctl.messages[-3:]


def test_foreign_skeleton_and_bad_files_are_errors_in_the_status(ctl, tmp_path):
    foreign = tmp_path / "foreign.bvh"
    foreign.write_text(walk_text(n_frames=80).replace("LowerArm_L", "ForeArm_L").replace("Toes_R", "ToeBase_R"))
    ctl.imports.import_bvh(foreign)
    settle(ctl)
    assert ctl.status.startswith("error: import:") and "cannot map the left arm" in ctl.status
    assert "LowerArm_L" in ctl.status and "Toes_R" in ctl.status and "--map" in ctl.status
    assert ctl.state.imported is None and ctl.motion is not None
    for bad, msg in ((tmp_path / "nope.bvh", "no such file"), (tmp_path, "no such file"), ("", "type the path")):
        ctl.imports.import_bvh(bad)
        assert msg in ctl.status, ctl.status
    (tmp_path / "x.txt").write_text("HIERARCHY")
    ctl.imports.import_bvh(tmp_path / "x.txt")
    assert "not a .bvh" in ctl.status
    broken = tmp_path / "broken.bvh"
    broken.write_text("HIERARCHY\nROOT Hips {\n")
    ctl.imports.import_bvh(broken)
    settle(ctl)
    assert ctl.status.startswith("error: import:") and "broken.bvh" in ctl.status


def test_without_an_encoder_optimisation_is_used(ctl, walk):
    model = ctl.session.model
    ctl.imports.opt_steps = 3
    ctl.imports.import_bvh(walk, window_start=10)
    settle(ctl)
    im = ctl.state.imported
    assert im.method == "optimisation" and im.window_start == 10, ctl.messages[-3:]
    # the status says why no encoder was used: none found, or (with the shipped assets/encoder.safetensors
    # present) none trained for this tiny generator
    assert any("no encoder" in m or "no matching encoder" in m for m in ctl.messages[-4:])
    wp = decode_w(im.w).reshape(model.n_latent, model.latent_dim)
    assert np.isfinite(wp).all() and not np.allclose(wp, model.w_avg.numpy()[None])


def test_edit_panel_directions_steps_scores_and_curve(edit_ckpt, cache_dir):
    ctl = make_ctl(edit_ckpt)
    try:
        assert ctl.edits.directions is None and "no directions file" in ctl.edits.directions_note
        ctl.edits.compute_directions(n=192)
        assert ctl.edits.directions_pending
        settle(ctl, 120)
        d = ctl.edits.directions
        assert d is not None and d.names and (edit_ckpt.parent / "tiny.directions.safetensors").is_file(), ctl.messages
        assert d.cosine.shape == (len(d.names),) * 2 and np.allclose(np.diag(d.cosine), 1.0)
        assert all(0 <= d.val_accuracy[n] <= 1 for n in d.names)
        name = d.names[0]
        n_hat = d.normals[name]
        ctl.set_psi(0.8)
        settle(ctl)
        base = ctl.motion.w_plus.copy()
        assert np.isfinite(ctl.edits.live_score(name))
        ctl.edits.set_step(name, 0.0)
        settle(ctl)
        assert np.array_equal(ctl.motion.w_plus, base), "step 0 changes nothing"
        s = 0.75
        ctl.edits.set_slots(2, 5)
        ctl.edits.set_step(name, s)
        settle(ctl)
        moved = ctl.motion.w_plus[0] - base[0]
        np.testing.assert_allclose(moved[2:6], np.broadcast_to(s * n_hat, (4, len(n_hat))), rtol=0, atol=1e-6)
        assert np.array_equal(ctl.motion.w_plus[0, :2], base[0, :2]) and np.array_equal(ctl.motion.w_plus[0, 6:],
                                                                                         base[0, 6:])
        assert ctl.state.edit.steps == {name: s} and ctl.state.edit.slots == [2, 5]
        # the selected direction's response curve (on the chosen slots), computed in the background
        ctl.edits.select_direction(name)
        settle(ctl)
        cv = ctl.edits.curve
        assert cv is not None and cv.name == name and len(cv.alphas) == 9
        assert np.all(np.diff(cv.alphas) > 0) and np.isfinite(cv.scores).all()
        assert cv.alphas[0] == pytest.approx(-ctl.edits.direction_radius(name)) and cv.slots == [2, 5]
        # its own step does not change the curve (no new job); another direction's does
        ran = len(ctl.worker.ran["curve"])
        ctl.edits.set_step(name, -0.5)
        settle(ctl)
        assert len(ctl.worker.ran["curve"]) == ran
        if len(d.names) > 1:
            ctl.edits.set_step(d.names[1], 0.3)
            settle(ctl)
            assert len(ctl.worker.ran["curve"]) == ran + 1
        ctl.edits.reset_steps()
        settle(ctl)
        assert np.array_equal(ctl.motion.w_plus, base)
        assert ctl.edits.curve.slots == [2, 5], "the curve keeps the slot range when nothing is edited"
        # a new controller finds the directions beside the checkpoint
        c2 = make_ctl(edit_ckpt)
        assert c2.edits.directions is not None and c2.edits.directions.names == d.names
        c2.worker.close()
    finally:
        ctl.worker.close()


@pytest.mark.gl
def test_state_with_an_imported_clip_and_an_edit_renders_the_same(edit_ckpt, walk, tiny_encoder, tmp_path,
                                                                   headless, cache_dir):
    from explorer.headless import HeadlessSession

    ctl = make_ctl(edit_ckpt)
    try:
        if ctl.edits.directions is None:
            ctl.edits.compute_directions(n=192)
            settle(ctl, 120)
        name = ctl.edits.directions.names[-1]
        ctl.imports.encoder_path = str(tiny_encoder)
        ctl.imports.import_bvh(walk, window_start=20)
        settle(ctl)
        ctl.edits.set_step(name, 0.6)
        ctl.edits.set_slots(0, 3)
        ctl.state.playback.frame = 21.0
        settle(ctl)
        ctl.camera.orbit(20, 5)
        want = ctl.motion.w_plus.copy()
        path = ctl.files.save_state(tmp_path / "imported.json")
        assert ctl.motion.roles == ["main", "original"]
        loaded = load_state(path)
        assert loaded.imported.path == str(walk.resolve()) and loaded.imported.window_start == 20
        assert loaded.edit.steps == {name: 0.6} and loaded.edit.slots == [0, 3]
        images = []
        for st in (ctl.state.copy(), loaded):
            hs = HeadlessSession(str(edit_ckpt), st)
            assert hs.controller.motion.roles == ["main", "original"]
            np.testing.assert_array_equal(hs.controller.motion.w_plus, ctl.motion.w_plus)
            images.append(hs.image(headless, (320, 200)))
            hs.close()
        assert images[0].std() > 5 and np.array_equal(images[0], images[1])
        # the window's controller loads it too: reconstruction, original and the clip's length
        ctl.files.load_state(path)
        settle(ctl)
        assert ctl.imports.clip_info is not None and ctl.imports.clip_info.n_frames == 100
        np.testing.assert_array_equal(ctl.motion.w_plus, want)
        assert ctl.motion.roles == ["main", "original"]
        # the video export (a headless child process) renders the imported clip too
        ctl.files.export_video(tmp_path / "imported.mp4", frames=2, size=(64, 48))
        end = time.monotonic() + 120
        while ctl.files.video is not None and time.monotonic() < end:
            ctl.update(0.0)
            time.sleep(0.05)
        assert (tmp_path / "imported.mp4").stat().st_size > 0, ctl.messages[-3:]
    finally:
        ctl.worker.close()


def test_direction_set_offers_the_calibrated_slot_range(tmp_path):
    """A direction whose metadata holds the calibrated edit_slots [lo, hi) is offered as the
    inclusive [lo, hi - 1]; one without (or with a malformed value) offers nothing."""
    from explorer.edits import load_direction_set
    from modi.latent.directions import Direction, save_directions

    def direction(md):
        n = np.zeros(8, np.float32)
        n[0] = 1.0
        return Direction(n, 0.0, 0.9, 0.8, 10, attr="hand_height", metadata=md)

    path = tmp_path / "x.directions.safetensors"
    save_directions(path, {"hand_height": direction({"edit_slots": [0, 8], "edit_radius": 4.0}),
                           "root_speed": direction({}), "crouch_depth": direction({"edit_slots": "bad"})})
    d = load_direction_set(path, latent_dim=8)
    assert d.suggested_slots == {"hand_height": [0, 7]} and d.radius["hand_height"] == 4.0


def test_variant_directions_score_their_base_attribute_and_read_as_such(tmp_path):
    """'<attr>.grad' and '<attr>.ortho' score their base attribute and carry a short tag in the panel."""
    from explorer.edits import load_direction_set
    from explorer.widgets.edit import short_name
    from modi.latent.directions import Direction, save_directions

    n = np.eye(8, dtype=np.float32)
    save_directions(tmp_path / "x.directions.safetensors", {
        "gradual_right_arm_lift": Direction(n[0], 0.0, 0.7, 0.6, 10, attr="gradual_right_arm_lift"),
        "gradual_right_arm_lift.grad": Direction(n[1], 0.0, 0.6, 0.6, 10, attr="gradual_right_arm_lift"),
        "hand_height.ortho": Direction(n[2], 0.0, 0.9, 0.8, 10, attr="hand_height")})
    d = load_direction_set(tmp_path / "x.directions.safetensors", latent_dim=8)
    assert d.attrs["gradual_right_arm_lift.grad"] == "gradual_right_arm_lift"
    assert [short_name(k) for k in d.names] == ["R arm lift", "R arm lift (grad)", "hand height (orth)"]


def test_each_direction_kind_names_itself_in_the_step_tooltip(tmp_path):
    """The kind comes from the metadata modi.latent.analysis writes ('method', 'orthogonal_to'),
    else from the name and shape; the slider's tooltip names it (not 'unit normal in W' for all)."""
    from explorer.edits import load_direction_set
    from explorer.widgets.edit import step_tooltip
    from modi.latent.directions import Direction, save_directions

    shipped = load_direction_set(REPO / "assets" / "default.directions.safetensors")
    assert shipped.kinds["gradual_right_arm_lift"] == "svm"
    assert shipped.kinds["gradual_right_arm_lift.grad"] == "gradient"
    assert shipped.kinds["gradual_right_arm_lift.path"] == "path"
    n, plus = np.eye(8, dtype=np.float32), np.ones((3, 8), np.float32)
    save_directions(tmp_path / "x.directions.safetensors", {
        "hand_height": Direction(n[0], 0.0, 0.9, 0.8, 10, attr="hand_height"),
        "hand_height.ortho": Direction(n[1], 0.0, 0.9, 0.8, 10, attr="hand_height",
                                       metadata={"method": "linear_svc", "orthogonal_to": ["root_speed"]}),
        "root_speed.grad": Direction(n[2], 0.0, 0.9, 0.8, 10, attr="root_speed"),  # no metadata: by name
        "root_speed.path": Direction(plus, 0.0, 0.9, 0.8, 10, attr="root_speed")})
    d = load_direction_set(tmp_path / "x.directions.safetensors", latent_dim=8, n_latent=3)
    assert d.kinds == {"hand_height": "svm", "hand_height.ortho": "ortho", "root_speed.grad": "gradient",
                       "root_speed.path": "path"}
    tips = {k: step_tooltip(k, 2.0) for k in ("svm", "gradient", "path", "ortho")}
    assert "SVM normal in W" in tips["svm"] and "mean-gradient direction in W" in tips["gradient"]
    assert "W+ path direction" in tips["path"] and "one vector per synthesis slot" in tips["path"]
    assert "orthogonalised" in tips["ortho"] and "SVM normal in W" in tips["ortho"]
    assert "in W" not in tips["path"].replace("in W+", "") and "optimised for" in tips["path"]
    assert len(set(tips.values())) == 4


def test_w_plus_directions_load_and_move_each_slot_by_its_own_vector(tmp_path):
    """A W+ ('.path') direction (L, D) loads beside W ones; steps add per-slot vectors on the chosen
    slots only, mixed with W directions; a file for other slot counts is refused by name."""
    from explorer.edits import apply_edit, edit_offset, load_direction_set
    from explorer.widgets.edit import short_name
    from modi.errors import ModiError
    from modi.latent.directions import Direction, save_directions

    L, D = 5, 8
    rng = np.random.default_rng(0)
    plus = rng.standard_normal((L, D)).astype(np.float32)
    flat = np.eye(D, dtype=np.float32)[0]
    path = tmp_path / "x.directions.safetensors"
    save_directions(path, {"gradual_right_arm_lift.path": Direction(plus, 0.0, 0.7, 0.6, 10,
                                                                    attr="gradual_right_arm_lift"),
                           "hand_height": Direction(flat, 0.0, 0.9, 0.8, 10, attr="hand_height")})
    d = load_direction_set(path, latent_dim=D, n_latent=L)
    assert short_name("gradual_right_arm_lift.path") == "R arm lift (path)"
    assert d.attrs["gradual_right_arm_lift.path"] == "gradual_right_arm_lift" and d.cosine.shape == (2, 2)
    assert edit_offset(d, {"hand_height": 2.0}, D).shape == (D,)
    off = edit_offset(d, {"hand_height": 2.0, "gradual_right_arm_lift.path": -0.5}, D)
    np.testing.assert_allclose(off, 2.0 * flat[None] - 0.5 * plus, atol=1e-6)
    base = rng.standard_normal((3, L, D)).astype(np.float32)
    w = apply_edit(base.copy(), off, 1, 3, rows=[0, 2])
    np.testing.assert_allclose(w[[0, 2]][:, 1:4] - base[[0, 2]][:, 1:4], np.broadcast_to(off[1:4], (2, 3, D)),
                               atol=1e-6)
    assert np.array_equal(w[:, [0, 4]], base[:, [0, 4]]) and np.array_equal(w[1], base[1])
    with pytest.raises(ModiError, match=r"gradual_right_arm_lift.path.*shape \(5, 8\)"):
        load_direction_set(path, latent_dim=D, n_latent=L + 1)


def test_response_curve_of_a_w_plus_direction_moves_each_slot_by_its_own_vector(tiny_ckpt, tmp_path):
    """The curve of a W+ direction scores G(base + α n[lo..hi]) on the chosen slots only."""
    from explorer.edits import load_direction_set, response_curve, roles_for
    from modi.latent.attributes import score_attributes
    from modi.latent.directions import Direction, save_directions
    from modi.model import Model

    model = Model.load(tiny_ckpt)
    L, D = model.n_latent, model.latent_dim
    plus = np.random.default_rng(1).standard_normal((L, D)).astype(np.float32)
    path = tmp_path / "x.directions.safetensors"
    save_directions(path, {"hand_height.path": Direction(plus, 0.0, 0.7, 0.6, 10, attr="hand_height")})
    dset = load_direction_set(path, latent_dim=D, n_latent=L)
    base = model.G.broadcast(model.sample_w(np.array([4]), 1.0))[0].detach().numpy()
    cv = response_curve(model, dset, "hand_height.path", base, 1, 2, radius=3.0, steps=5)
    w = np.repeat(base[None], 5, 0)
    w[:, 1:3] += np.linspace(-3.0, 3.0, 5)[:, None, None] * plus[None, 1:3]
    mb = model.synthesize(torch.as_tensor(w))
    expect = score_attributes("hand_height", mb.joints, roles_for(model.skeleton.names), contacts=mb.contacts)
    np.testing.assert_allclose(cv.scores, expect, rtol=1e-5, atol=1e-6)
    assert cv.slots == [1, 2] and np.ptp(cv.scores) > 0
