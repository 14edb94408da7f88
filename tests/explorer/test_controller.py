"""State + controller + worker with a real (tiny) checkpoint, no window."""
from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from ctl_helpers import loaded_controller, settle

from explorer.controller import Controller
from explorer.jobs import Session, make_worker
from explorer.latents import crowd_layout, interpolate, latent_w
from explorer.state import ExplorerState, Latent, StateError, decode_w, encode_w, load_state, save_state
from explorer.worker import Worker


@pytest.fixture()
def ctl(tiny_ckpt, cache_dir):
    state = ExplorerState()
    state.map.n, state.map.method, state.map.k = 96, "pca", 4
    c = loaded_controller(tiny_ckpt, state)
    assert c.model_info is not None and c.map_stage == "final" and c.motion is not None, c.messages
    yield c
    c.worker.close()


def test_state_json_round_trip_and_clear_errors(tmp_path):
    s = ExplorerState()
    s.latent = Latent(seed=None, w=encode_w(np.linspace(-1, 1, 32)), label="W")
    s.psi, s.crowd.n, s.camera = 0.4, 12, {"target": [0, 1, 0], "yaw_deg": 10.0, "pitch_deg": 5.0, "distance": 3.0}
    path = save_state(s, tmp_path / "s.json")
    assert load_state(path) == s
    assert not list(tmp_path.glob(".*tmp")), "atomic write leaves no temp file"
    np.testing.assert_array_equal(decode_w(load_state(path).latent.w), np.linspace(-1, 1, 32).astype(np.float32))
    bad = json.loads(path.read_text())
    for key, value, msg in (("psi", 2.5, "psi"), ("version", 99, "newer"), ("view", "nope", "view"),
                            ("crowd", {"n": 0}, "crowd.n"), ("bogus", 1, "unknown field")):
        d = dict(bad, **{key: value})
        (tmp_path / "bad.json").write_text(json.dumps(d))
        with pytest.raises(StateError, match=msg):
            load_state(tmp_path / "bad.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(StateError, match="not valid JSON"):
        load_state(tmp_path / "bad.json")


def test_clicking_a_map_point_selects_that_samples_w(ctl):
    m = ctl.map
    _, d = m.nearest(m.coords, 2)
    i = int(np.argmax(d[:, 1]))  # an isolated point: the click cannot hit a neighbour
    ctl.click_map(m.coords[i], pick_radius=0.01)
    assert ctl.state.map.selected == i
    np.testing.assert_array_equal(decode_w(ctl.state.latent.w), m.w[i])
    settle(ctl)
    ctl.set_psi(1.0)
    settle(ctl)
    assert np.array_equal(ctl.motion.w_plus[0], np.repeat(m.w[i][None], ctl.model_info.n_latent, 0))
    assert ctl.last_click_latency is not None


def test_click_in_empty_space_blends_the_nearest_samples(ctl):
    xy = np.array([0.5, 0.5])
    ctl.click_map(xy, pick_radius=0.0)
    assert ctl.state.map.selected is None
    np.testing.assert_allclose(decode_w(ctl.state.latent.w), ctl.map.blend_at(xy, k=8), rtol=0, atol=0)
    settle(ctl)
    assert ctl.motion.joints.shape[0] == 1


def test_psi_zero_gives_w_avg_exactly(ctl):
    ctl.set_seed(5)
    ctl.set_psi(0.0)
    settle(ctl)
    w_avg = ctl.session.model.w_avg.numpy()
    assert np.array_equal(ctl.motion.w_plus[0], np.broadcast_to(w_avg, ctl.motion.w_plus[0].shape))


def test_interpolation_endpoints_are_exact(ctl):
    m, model = ctl.map, ctl.session.model
    ctl.set_psi(1.0)
    ctl.set_endpoint("A", map_index=3)
    w_b = m.blend_at([0.3, 0.7])
    ctl.set_endpoint("B", w=w_b)
    ctl.set_view("interp")
    for t, want in ((0.0, m.w[3]), (1.0, w_b)):
        ctl.set_t(t)
        settle(ctl)
        assert np.array_equal(ctl.motion.main_w[0], want), t
        assert np.array_equal(ctl.motion.w_plus[0, 0], want)
    ctl.set_t(0.25)
    settle(ctl)
    np.testing.assert_allclose(ctl.motion.main_w[0], 0.75 * m.w[3] + 0.25 * w_b, atol=1e-6)
    assert ctl.motion.roles == ["main", "ghost A", "ghost B"]
    # slerp in Z between two seeds: still exact at the ends
    a, b = {"seed": 11, "w": None}, {"seed": 12, "w": None}
    for t, lat in ((0.0, a), (1.0, b)):
        assert np.array_equal(interpolate(model, a, b, t, "slerp"), latent_w(model, lat))
    mid = interpolate(model, a, b, 0.5, "slerp")
    assert np.isfinite(mid).all() and not np.array_equal(mid, latent_w(model, a))


def test_style_mixing_takes_coarse_slots_from_a(ctl):
    ctl.set_psi(1.0)
    ctl.set_endpoint("A", map_index=1)
    ctl.set_endpoint("B", map_index=2)
    ctl.set_crossover(5)
    ctl.set_view("mix")
    settle(ctl)
    wp = ctl.motion.w_plus[0]
    assert np.array_equal(wp[:5], np.repeat(ctl.map.w[1][None], 5, 0))
    assert np.array_equal(wp[5:], np.repeat(ctl.map.w[2][None], len(wp) - 5, 0))


def test_worker_drops_stale_requests():
    started, release = threading.Event(), threading.Event()

    def slow(payload, ctx):
        started.set()
        release.wait(5)
        return payload * 10

    w = Worker({"motion": ("fast", slow)})
    first = w.submit("motion", 1)
    assert started.wait(5)
    versions = [w.submit("motion", i) for i in range(2, 12)]  # queued while the first one runs
    release.set()
    assert w.wait_idle(10)
    results = w.poll()
    w.close()
    assert [r.version for r in results] == [first, versions[-1]]
    assert results[-1].value == 110 and w.dropped["motion"] == 9
    assert w.ran["motion"] == [first, versions[-1]]


def test_controller_shows_the_newest_motion_while_a_slider_moves(ctl):
    ctl.set_crowd(n=16)
    for k in range(20):  # a fast slider drag: one request per frame
        ctl.set_psi(0.05 * k)
        ctl.update(1 / 60)
        time.sleep(0.002)
    settle(ctl)
    assert ctl.worker.dropped["motion"] > 0
    assert ctl.motion.spec["psi"] == pytest.approx(0.95) and ctl.motion.joints.shape[0] == 16


def test_the_status_line_says_what_is_shown(ctl, tiny_encoder, tmp_path):
    """After an import the status says the reconstruction is shown; a map click, a seed or an
    interpolation that replaces it says so once its motion is in; sliders (ψ, t) add no message."""
    from modi.data.synthetic import walk_text

    walk = tmp_path / "my walk.bvh"
    walk.write_text(walk_text(n_frames=80, seed=3))
    ctl.imports.set_options(encoder=str(tiny_encoder))
    ctl.imports.import_bvh(walk)
    settle(ctl)
    assert ctl.status.startswith("showing the reconstruction of my walk.bvh [0-63]"), ctl.messages[-4:]
    assert any(m.startswith("imported my walk.bvh") for m in ctl.messages[-4:])
    m = ctl.map
    i = int(np.argmax(m.nearest(m.coords, 2)[1][:, 1]))
    ctl.click_map(m.coords[i], pick_radius=0.01)
    assert "reconstruction" in ctl.status, "the old motion is still shown until the new one is in"
    settle(ctl)
    assert ctl.status == f"showing map sample {i} (cluster {int(m.labels[i])})"
    ctl.set_psi(0.3)
    settle(ctl)
    assert ctl.status == f"showing map sample {i} (cluster {int(m.labels[i])})"
    ctl.set_seed(5)
    settle(ctl)
    assert ctl.status == "showing seed 5"
    ctl.set_endpoint("A", map_index=i)
    ctl.imports.use("B")
    ctl.set_view("interp")
    settle(ctl)
    assert ctl.status == (f"showing the lerp interpolation from A (map sample {i} (cluster {int(m.labels[i])})) "
                          "to B (the reconstruction of my walk.bvh [0-63] (encoder))")
    n = len(ctl.messages)
    ctl.set_t(0.8)
    settle(ctl)
    assert len(ctl.messages) == n
    ctl.set_view("single")
    ctl.set_crowd(n=4)
    settle(ctl)
    assert ctl.status == "showing seed 5 in a crowd of 4"


def test_crowd_layouts_jitter_and_time_offsets(ctl):
    for layout in ("grid", "circle", "random"):
        p = crowd_layout(40, layout, 1.5, seed=3)
        d = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(40) * 1e9
        assert p.shape == (40, 2) and d.min() >= 1.5 * 0.999, layout
    ctl.set_psi(1.0)
    ctl.select_map_point(7)
    ctl.set_crowd(n=9, layout="circle", jitter=0.5, time_offsets=True, seed=4)
    settle(ctl)
    mo = ctl.motion
    assert np.array_equal(mo.w_plus[0, 0], ctl.map.w[7]), "agent 0 is the shown W"
    assert not np.array_equal(mo.w_plus[1], mo.w_plus[2]) and mo.offsets[0] == 0 and mo.offsets[1:].any()


def test_playback_is_time_based_and_loops(ctl):
    ctl.set_continuous(False)
    settle(ctl)
    p = ctl.state.playback
    p.frame, p.playing, p.speed, p.loop = 0.0, True, 1.0, True
    ctl.update(0.5)  # half a second at 30 fps
    assert p.frame == pytest.approx(15.0)
    ctl.update(2.0)
    assert p.frame == pytest.approx((15 + 60) % 64)
    ctl.toggle_play()
    ctl.step_frame(+1)
    assert not p.playing and p.frame == 12
    ctl.set_loop(False)
    ctl.toggle_play()
    ctl.update(10.0)
    assert p.frame == 63 and not p.playing


def test_continuous_playback_goes_on_past_the_window(ctl, tiny_encoder, monkeypatch, tmp_path):
    monkeypatch.setenv("MODI_ENCODER", str(tiny_encoder))
    ctl.set_style(clean_feet=False)  # the motion as generated (the planted one: the next test)
    settle(ctl)
    p = ctl.state.playback
    assert p.continuous and ctl.motion.endless and ctl.n_frames == 64
    first = ctl.motion.joints.copy()
    for _ in range(40):  # 4 s of playback in 0.1 s steps, waiting for the worker after each
        ctl.update(0.1)
        settle(ctl)
    assert p.frame == pytest.approx(120.0) and ctl.n_frames >= 120 + 48
    np.testing.assert_array_equal(ctl.motion.joints[:, :56], first[:, :56])  # the window's frames stay
    from modi import Model

    whole = Model.load(ctl.model_info.path).decode(ctl.stream.raw).joints  # the stream decoded at once
    assert ctl.stream.raw.shape[-1] == ctl.n_frames
    np.testing.assert_allclose(ctl.motion.joints, whole, atol=2e-4)  # chunks placed on the trajectory so far
    # what was appended continues the trajectory: no jump at any seam larger than inside a window
    hips = ctl.motion.joints[0, :, 0]
    step = np.linalg.norm(np.diff(hips, axis=0), axis=-1)
    assert step[56:].max() < 4 * step[:55].max() + 0.05
    from modi.io.bvh import read_bvh

    out = tmp_path / "endless.bvh"
    ctl.files.export_bvh(out)  # the whole continued motion, not its first window
    settle(ctl)
    assert read_bvh(out).num_frames == ctl.n_frames
    ctl.set_continuous(False)
    settle(ctl)
    assert ctl.n_frames == 64 and not ctl.motion.endless and p.frame <= 63


def test_clean_feet_plant_the_endless_stream_as_if_it_were_one_clip(ctl, tiny_encoder, monkeypatch, tmp_path):
    """On by default: the window and each continuation are planted as they arrive, with the
    planting's state handed over, so what is shown equals the whole stream planted at once (a pin
    never jumps at a hand-over)."""
    from modi import Model
    from modi.apps.footplant import plant_feet

    monkeypatch.setenv("MODI_ENCODER", str(tiny_encoder))
    assert ctl.state.style.clean_feet and ctl.motion.endless
    for _ in range(40):
        ctl.update(0.1)
        settle(ctl)
    model = Model.load(ctl.model_info.path)
    whole = model.decode(ctl.stream.raw)
    on = whole.contacts > 0.5
    assert on.any() and (~on).any(), "the tiny generator's feet both touch and leave the ground"
    planted, _ = plant_feet(whole.joints, whole.contacts, model.skeleton)
    assert np.abs(planted - whole.joints).max() > 1e-3  # the planting moved feet
    np.testing.assert_allclose(ctl.motion.joints, planted, atol=2e-4)
    from modi.io.bvh import read_bvh

    out = tmp_path / "planted.bvh"
    ctl.files.export_bvh(out)  # the whole stream, its feet cleaned by modi.apps.footik
    settle(ctl)
    assert read_bvh(out).num_frames == ctl.n_frames and not ctl.errors
    ctl.set_style(clean_feet=False)
    settle(ctl)
    np.testing.assert_allclose(ctl.motion.joints[:, :56], whole.joints[:, :56], atol=2e-4)


def test_continuous_playback_without_an_encoder_loops_with_a_note(ctl, tmp_path, monkeypatch):
    monkeypatch.setenv("MODI_ENCODER", str(tmp_path / "none.safetensors"))
    for _ in range(30):
        ctl.update(0.1)
        settle(ctl)
    assert not ctl.errors
    if ctl.motion.endless:  # an encoder for the tiny generator was found after all: nothing to check
        pytest.skip("an encoder matched the tiny generator")
    assert any("endless playback is off" in m for m in ctl.messages)
    assert ctl.state.playback.frame < 64


def test_play_cluster_cycles_its_members(ctl):
    c = int(ctl.map.labels[0])
    members = ctl.map.members(c)
    ctl.play_cluster(c)
    assert ctl.state.map.selected == members[0]
    ctl.update(64 / 30 + 0.01)  # one loop of the clip
    assert ctl.state.map.selected == members[1 % len(members)]


def test_map_comes_from_the_cache_quickly(ctl):
    w = make_worker(Session(embed_server=False))
    c2 = Controller(ctl.state.copy(), w)
    t0 = time.perf_counter()
    c2.load_checkpoint(ctl.model_info.path)
    settle(c2)
    assert c2.map_from_cache and c2.map_stage == "final"
    assert time.perf_counter() - t0 < 5.0  # load + cache hit (the cache read itself is ms)
    np.testing.assert_array_equal(c2.map.coords, ctl.map.coords)
    w.close()


@pytest.mark.gl
def test_saved_and_loaded_state_renders_the_same_image(ctl, tmp_path, headless):
    from explorer.headless import HeadlessSession

    ctl.select_map_point(5)
    ctl.set_psi(0.6)
    ctl.set_crowd(n=3, layout="grid", spacing=1.2)
    ctl.state.playback.frame = 17.0
    settle(ctl)
    ctl.camera.orbit(25, 10)
    path = ctl.files.save_state(tmp_path / "view.json")
    images = []
    for st in (ctl.state.copy(), load_state(path)):
        hs = HeadlessSession(ctl.model_info.path, st)
        images.append(hs.image(headless, (320, 200)))
        hs.close()
    assert images[0].shape == (200, 320, 3) and images[0].std() > 5
    assert np.array_equal(images[0], images[1])


def test_export_bvh_of_the_shown_motion(ctl, tmp_path):
    from modi.io.bvh import read_bvh

    ctl.select_map_point(2)
    settle(ctl)
    ctl.files.export_bvh(tmp_path / "out" / "motion.bvh")
    settle(ctl)
    data = read_bvh(tmp_path / "out" / "motion.bvh")
    assert data.num_frames == ctl.motion.n_frames and abs(data.fps - 30) < 1e-3
    ctl.files.export_bvh(tmp_path / "motion.txt")
    settle(ctl)
    assert any("needs a .bvh" in e for e in ctl.errors)


@pytest.mark.gl
def test_video_export_runs_in_a_child_process(ctl, tmp_path, need_egl):
    ctl.files.export_video(tmp_path / "v.mp4", frames=3, size=(64, 48))
    end = time.monotonic() + 120
    while ctl.files.video is not None and time.monotonic() < end:
        ctl.update(0.0)
        time.sleep(0.05)
    assert (tmp_path / "v.mp4").stat().st_size > 0, ctl.messages[-3:]
    ctl.files.export_video(tmp_path / "odd.mp4", frames=3, size=(65, 48))
    assert any("even" in e for e in ctl.errors) and not (tmp_path / "odd.mp4").exists()


def test_a_checkpoint_that_fails_to_load_leaves_the_state_on_the_running_one(ctl, tmp_path):
    before = ctl.state.checkpoint, ctl.state.checkpoint_hash
    bad = tmp_path / "cut.safetensors"
    bad.write_bytes(open(ctl.model_info.path, "rb").read()[:1000])
    ctl.load_checkpoint(bad)
    settle(ctl)
    assert ctl.errors and "cut.safetensors" in ctl.errors[-1]
    assert (ctl.state.checkpoint, ctl.state.checkpoint_hash) == before  # Ctrl+S saves what is shown
