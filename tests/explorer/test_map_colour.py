"""The map's colourings (cluster / attribute score / predicted action), legends, cluster labels, NMI,
map spaces, their state fields, the map job's motion measurements and the recolour path through EGL."""
from __future__ import annotations

import json
import os
import pickle
import time
from pathlib import Path

import numpy as np
import pytest

from explorer.map_colours import MapMotion, cluster_labels, colouring, nmi, viridis
from explorer.state import ExplorerState, StateError, load_state, save_state
from modi import MapData

ACTIONS = ["walk", "run", "wave"]


def toy_map(n_per: int = 20, seed: int = 0) -> tuple[MapData, MapMotion]:
    """3 clusters of n_per points around three centres; actions mostly follow the clusters."""
    rng = np.random.default_rng(seed)
    labels = np.repeat(np.arange(3), n_per).astype(np.int32)
    centres = np.array([[0.25, 0.25], [0.75, 0.3], [0.5, 0.8]])
    coords = np.clip(centres[labels] + rng.normal(0, 0.04, (len(labels), 2)), 0.05, 0.95)
    pred = labels.copy()
    pred[::5] = (pred[::5] + 1) % 3  # every 5th sample is another action
    n = len(labels)
    m = MapData(rng.normal(size=(n, 8)), np.arange(n), coords, labels, "pca", 3)
    scores = {"root_speed": np.linspace(0.0, 2.0, n).astype(np.float32),
              "hand_height": rng.normal(size=n).astype(np.float32)}
    return m, MapMotion("h", n, list(ACTIONS), pred.astype(np.int32), rng.normal(size=(n, 16)).astype(np.float32),
                        scores)


# ----------------------------------------------------------------------------------- pure colourings
def test_colours_per_mode_have_the_right_shape_and_change_with_the_mode():
    m, mm = toy_map()
    n = len(m.w)
    cols = {mode: colouring(m, mm, mode, "root_speed") for mode in ("cluster", "attribute", "action")}
    for mode, c in cols.items():
        assert c.mode == mode and c.colors.shape == (n, 3) and c.colors.dtype == np.float32
        assert 0.0 <= c.colors.min() and c.colors.max() <= 1.0
    assert not np.allclose(cols["cluster"].colors, cols["attribute"].colors)
    assert not np.allclose(cols["action"].colors, cols["cluster"].colors)
    # one colour per cluster / per action, and a ramp along the attribute
    assert len(np.unique(cols["cluster"].colors, axis=0)) == 3
    assert len(np.unique(cols["action"].colors, axis=0)) == 3
    np.testing.assert_allclose(cols["attribute"].colors[0], viridis(0.0), atol=1e-6)  # the lowest score
    np.testing.assert_allclose(cols["attribute"].colors[-1], viridis(1.0), atol=1e-6)
    other = colouring(m, mm, "attribute", "hand_height").colors
    assert not np.allclose(other, cols["attribute"].colors)  # another attribute, other colours
    with pytest.raises(ValueError, match="colour mode"):
        colouring(m, mm, "rainbow")


def test_legends_name_what_the_colours_mean():
    m, mm = toy_map()
    att = colouring(m, mm, "attribute", "root_speed").legend
    s = mm.scores["root_speed"]
    assert att.title == "root_speed" and att.bar.shape == (64, 3)
    assert att.vmin == pytest.approx(np.percentile(s, 1)) and att.vmax == pytest.approx(np.percentile(s, 99))
    assert att.data_min == pytest.approx(0.0) and att.data_max == pytest.approx(2.0)
    act = colouring(m, mm, "action").legend
    counts = np.bincount(mm.pred, minlength=3)
    assert [(e[0], e[2]) for e in act.entries] == sorted(((ACTIONS[i], int(counts[i])) for i in range(3)),
                                                         key=lambda t: -t[1])
    cl = colouring(m, mm, "cluster").legend
    assert [e[0] for e in cl.entries] == ["0", "1", "2"] and [e[2] for e in cl.entries] == [20, 20, 20]
    assert "k=3" in cl.title


def test_missing_inputs_fall_back_to_cluster_colours_with_a_note():
    m, mm = toy_map()
    pending = colouring(m, None, "action")
    assert pending.mode == "cluster" and "being classified" in pending.legend.note
    no_clf = MapMotion("h", len(m.w), [], None, None, mm.scores, note="no classifier for this skeleton (x)")
    off = colouring(m, no_clf, "action")
    assert off.mode == "cluster" and off.legend.note == "action colouring off: no classifier for this skeleton (x)"
    assert off.labels == []  # no actions, no cluster labels
    assert colouring(m, no_clf, "attribute", "root_speed").mode == "attribute"  # scores need no classifier
    assert "no scores of 'jump_height'" in colouring(m, mm, "attribute", "jump_height").legend.note
    preview = colouring(m, mm, "cluster", clustered=False)
    assert preview.colors is None and preview.labels == []
    assert colouring(m, mm, "action", clustered=False).colors.shape == (len(m.w), 3)  # actions are known
    wrong_n = MapMotion("h", 5, list(ACTIONS), np.zeros(5, np.int32))
    assert colouring(m, wrong_n, "action").mode == "cluster"  # measurements of other samples are not used


def test_cluster_labels_give_the_majority_action_and_its_purity():
    clusters = np.array([0] * 10 + [1] * 5 + [2] * 4)
    pred = np.array([0] * 7 + [1] * 3 + [2] * 5 + [1, 1, 2, 2])  # 70 % walk, 100 % wave, a 2-2 tie
    coords = np.zeros((len(clusters), 2))
    coords[:10] = np.c_[np.linspace(0.1, 0.3, 10), np.full(10, 0.2)]
    coords[10:15] = [0.8, 0.8]
    coords[15:] = [[0.4, 0.5], [0.5, 0.5], [0.6, 0.5], [0.9, 0.9]]
    labs = cluster_labels(coords, clusters, pred, ACTIONS)
    assert [(lb.cluster, lb.action, lb.size) for lb in labs] == [(0, "walk", 10), (1, "wave", 5), (2, "run", 4)]
    assert [lb.purity for lb in labs] == pytest.approx([0.7, 1.0, 0.5])
    assert [lb.text for lb in labs] == ["walk 70%", "wave 100%", "run 50%"]
    assert labs[0].xy == pytest.approx((0.2, 0.2), abs=0.012)  # a member next to the middle
    assert labs[2].xy in [tuple(c) for c in coords[15:]]  # always on a member, never in empty space
    m, mm = toy_map()
    got = colouring(m, mm, "cluster").labels  # 4 of 5 samples per cluster keep the cluster's action
    assert [lb.action for lb in got] == ACTIONS and [lb.purity for lb in got] == pytest.approx([0.8] * 3)


def test_cluster_labels_are_spread_apart():
    from explorer.map_colours import spread_labels

    xy = np.array([[50.0, 50.0], [55.0, 52.0], [58.0, 49.0], [200.0, 50.0]])
    wh = np.array([[40.0, 12.0]] * 4)
    out = spread_labels(xy, wh, gap=1.0)
    np.testing.assert_array_equal(out[:, 0], xy[:, 0])  # only moved down
    assert out[3, 1] == 50.0 and out[2, 1] == 49.0  # the far one and the topmost stay
    for i in range(4):
        for j in range(i):
            assert (abs(out[i, 0] - out[j, 0]) >= 41.0 or abs(out[i, 1] - out[j, 1]) >= 13.0), (i, j)


def test_nmi_matches_sklearn_and_its_limits():
    from sklearn.metrics import normalized_mutual_info_score as sk

    rng = np.random.default_rng(1)
    for _ in range(5):
        a, b = rng.integers(0, 6, 300), rng.integers(0, 4, 300)
        b[:150] = a[:150] % 4
        assert nmi(a, b) == pytest.approx(sk(a, b), abs=1e-12)
    a = rng.integers(0, 5, 200)
    assert nmi(a, (a + 2) % 5 + 10) == pytest.approx(1.0)  # a relabelling is a perfect match
    assert nmi(np.zeros(10), np.zeros(10)) == 1.0 and nmi(np.zeros(10), np.arange(10)) == 0.0
    assert nmi(np.repeat([0, 1], 500), np.tile([0, 1], 500)) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="different lengths"):
        nmi([0, 1], [0])


def test_motion_spaces_and_their_cache_keys():
    from modi import map_cache_key

    key = map_cache_key("abc", 4096, 0, "umap", 8, 1.0)
    assert key == map_cache_key("abc", 4096, 0, "umap", 8, 1.0, space="w")  # W maps keep their old keys
    clf = map_cache_key("abc", 4096, 0, "umap", 8, 1.0, space="classifier", extra="d1")
    assert clf.startswith("umap-classifier-n4096-k8-") and clf[-16:] != key[-16:]
    assert clf != map_cache_key("abc", 4096, 0, "umap", 8, 1.0, space="classifier", extra="d2")
    _, mm = toy_map()
    assert mm.space("classifier").shape == (60, 16)
    z = mm.space("attributes")
    assert z.shape == (60, 2) and np.allclose(z.mean(0), 0, atol=1e-5) and np.allclose(z.std(0), 1, atol=1e-4)
    assert MapMotion("h", 3).space("classifier") is None and MapMotion("h", 3).space("attributes") is None


# ----------------------------------------------------------------------------------- state
def test_state_round_trip_of_the_map_colouring_and_space(tmp_path):
    s = ExplorerState()
    assert (s.map.space, s.map.colour, s.map.colour_attribute) == ("w", "cluster", "root_speed")
    s.map.space, s.map.colour, s.map.colour_attribute = "classifier", "attribute", "hand_height"
    path = save_state(s, tmp_path / "s.json")
    back = load_state(path)
    assert back == s and (back.map.space, back.map.colour, back.map.colour_attribute) == (
        "classifier", "attribute", "hand_height")
    d = json.loads(path.read_text())
    for key in ("space", "colour", "colour_attribute"):  # an older file without them gets the defaults
        del d["map"][key]
    (tmp_path / "old.json").write_text(json.dumps(d))
    assert load_state(tmp_path / "old.json").map.colour == "cluster"
    d = json.loads(path.read_text())
    d["map"]["colour_attribute"] = "grad"  # the reference's alias of gradual_right_arm_lift is fine
    (tmp_path / "alias.json").write_text(json.dumps(d))
    assert load_state(tmp_path / "alias.json").map.colour_attribute == "grad"
    for field, value, msg in (
            ("colour", "rainbow", "map.colour: 'rainbow' is not one of cluster, attribute, action"),
            ("space", "z", "map.space: 'z' is not one of w, classifier, attributes"),
            ("colour_attribute", "speediness", "map.colour_attribute: 'speediness' is not an attribute; known: "),
            ("colour_attribute", 3, "map.colour_attribute: 3 is not an attribute"),
            ("space", ["w"], "map.space: \\['w'\\] is not one of")):
        d = json.loads(path.read_text())
        d["map"][field] = value
        (tmp_path / "bad.json").write_text(json.dumps(d))
        with pytest.raises(StateError, match=msg):
            load_state(tmp_path / "bad.json")


# ----------------------------------------------------------------------------------- the map job
class _Ctx:
    version, tag = 0, ""

    def __init__(self):
        self.posts, self.messages = [], []

    def progress(self, fraction, message):
        self.messages.append(message)

    def post(self, value, stage):
        self.posts.append((stage, value))

    def cancelled(self):
        return False


def _tiny_classifier(path: Path, names) -> Path:
    """A random classifier (3 actions) for joints ``names``."""
    import torch

    from modi.evaluation.classifier import Classifier, ClassifierConfig, save_classifier

    torch.manual_seed(0)
    clf = Classifier(ClassifierConfig(n_joints=len(names), n_classes=3, heading="any", width=8, feature_dim=16),
                     {"labels": list(ACTIONS), "input": {"joints": list(names)}})
    save_classifier(path, clf.eval())
    return path


def test_map_job_without_a_classifier_for_the_skeleton(tiny_ckpt, cache_dir, tmp_path):
    """A classifier of another skeleton: the map gets attribute scores, no actions, and says why;
    the W map is posted before its motions are measured; reopening comes from the cache."""
    from explorer.jobs import Session, map_classifier
    from explorer.requests import MapRequest
    from modi import Model, ModiError

    model = Model.load(tiny_ckpt)
    other = str(_tiny_classifier(tmp_path / "other.safetensors", [f"j{i}" for i in range(5)]))
    s = Session(model, embed_server=False)
    ctx = _Ctx()
    res = s.build_map(MapRequest(32, "pca", 3, classifier=other), ctx)
    mm = res.motion
    assert res.stage == "final" and not res.from_cache and mm is not None and mm.n == 32
    assert mm.pred is None and mm.features is None and not mm.has_actions
    assert mm.note == (f"no classifier for this skeleton (other.safetensors was trained on 5 joints, the model has "
                       f"{len(model.skeleton.names)})")
    assert {"root_speed", "hand_height"} <= set(mm.scores) and mm.scores["root_speed"].shape == (32,)
    assert res.nmi == {}
    assert pickle.loads(pickle.dumps(res)).motion.scores.keys() == mm.scores.keys()  # results cross processes
    early = [v for st, v in ctx.posts if st == "map" and v.motion_pending]
    assert early and early[0].motion is None and early[0].data is not None  # the map came first
    off = colouring(res.data, mm, "action")
    assert off.mode == "cluster" and "action colouring off: no classifier for this skeleton" in off.legend.note
    assert colouring(res.data, mm, "attribute", "root_speed").colors.shape == (32, 3)
    assert sorted(p.name.split("-")[1] for p in cache_dir.glob("map-*.npz")) == ["motion", "pca"]
    again = s.build_map(MapRequest(32, "pca", 3, classifier=other), _Ctx())  # reopening: all from the cache
    assert again.from_cache and again.motion.n == 32 and again.motion.pred is None
    np.testing.assert_array_equal(again.motion.scores["root_speed"], mm.scores["root_speed"])
    att = s.build_map(MapRequest(32, "pca", 3, "attributes", other), _Ctx())  # a map of the attribute scores
    assert att.data.space == "attributes" and att.data.coords.shape == (32, 2)
    assert not np.allclose(att.data.coords, res.data.coords)
    with pytest.raises(ModiError, match="no map of classifier: no classifier for this skeleton"):
        s.build_map(MapRequest(32, "pca", 3, "classifier", other), _Ctx())
    clf, note, digest = map_classifier(str(tmp_path / "missing.safetensors"), model.skeleton.names)
    assert clf is None and digest == "" and note.startswith("no classifier file ")


def test_a_cancelled_map_job_resumes_its_motions(tiny_ckpt, cache_dir):
    """A newer request cancels the map job mid-synthesis; the next one for the same samples goes on
    from the batches done and ends with the same measurements."""
    from explorer import jobs
    from explorer.requests import MapRequest
    from modi import Model

    class Cancelling(_Ctx):
        def cancelled(self):
            return any(m.startswith("motions of the map: 128/") for m in self.messages)

    s = jobs.Session(Model.load(tiny_ckpt), embed_server=False)
    assert s.build_map(MapRequest(200, "pca", 3), Cancelling()) is jobs.cancelled_marker()
    assert [len(v) for v in jobs._MOTION_PARTIAL.values()] == [3]  # the batches done: 0, 64 and 128
    ctx = _Ctx()
    res = s.build_map(MapRequest(200, "pca", 3), ctx)
    done = [m for m in ctx.messages if m.startswith("motions of the map:")]
    assert done[0].startswith("motions of the map: 192/200") and res.motion.n == 200 and not jobs._MOTION_PARTIAL
    for f in cache_dir.glob("map-motion-*.npz"):
        f.unlink()
    fresh = s.build_map(MapRequest(200, "pca", 3), _Ctx()).motion
    for a, v in fresh.scores.items():
        np.testing.assert_allclose(res.motion.scores[a], v, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(res.motion.pred, fresh.pred)


def test_map_job_and_controller_with_a_classifier(tiny_ckpt, cache_dir, tmp_path):
    """With a classifier for the skeleton: predicted actions, features, a map of the features, the
    NMI of every space; the controller's colouring choices recolour without a job."""
    from dataclasses import replace

    from ctl_helpers import settle

    from explorer.controller import Controller
    from explorer.jobs import Session, make_worker
    from explorer.requests import MapRequest
    from modi import Model

    model = Model.load(tiny_ckpt)
    clf_path = _tiny_classifier(tmp_path / "clf.safetensors", model.skeleton.names)
    s = Session(model, embed_server=False)
    res = s.build_map(MapRequest(48, "pca", 3, "classifier", str(clf_path)), _Ctx())
    mm = res.motion
    assert mm.has_actions and mm.actions == ACTIONS and mm.pred.shape == (48,) and mm.features.shape == (48, 16)
    assert res.data.space == "classifier" and set(res.nmi) == {"w", "classifier", "attributes"}
    assert res.nmi["classifier"] == pytest.approx(nmi(res.data.labels, mm.pred))
    assert all(0.0 <= v <= 1.0 for v in res.nmi.values())
    labs = colouring(res.data, mm, "cluster").labels
    assert len(labs) == 3 and all(lb.action in ACTIONS and 0 < lb.purity <= 1 for lb in labs)

    state = ExplorerState()
    state.map.n, state.map.method, state.map.k = 48, "pca", 3
    c = Controller(state, make_worker(Session(embed_server=False)))
    try:
        c.load_checkpoint(tiny_ckpt)
        settle(c)
        assert c.map is not None and c.map_motion is not None and c.map_motion.has_actions  # the shipped one
        assert set(c.map_nmi) == {"w", "classifier", "attributes"}
        colors, key = c.map_point_colours()
        assert colors.shape == (48, 3)
        c.set_map_colouring("attribute", "root_speed")
        colors2, key2 = c.map_point_colours()
        assert key2 != key and not np.allclose(colors, colors2) and c.state.map.colour == "attribute"
        assert c.map_colouring().legend.title == "root_speed"
        assert not c.worker.busy()  # recolouring is no job
        c.set_map_colouring("attribute", "nonsense")
        assert "map.colour_attribute: 'nonsense' is not an attribute" in c.errors[-1]
        assert c.state.map.colour_attribute == "root_speed"
        c.set_map_colouring("action")
        assert c.map_colouring().mode == "action" and len(c.map_colouring().labels) == 3
        c.set_map_space("classifier")
        settle(c)
        assert c.map.space == "classifier" and c.map_stage == "final" and c.state.map.space == "classifier"
        assert c.map_motion.has_actions
        c.map_motion = replace(c.map_motion, pred=None, actions=[], note="no classifier for this skeleton (t)")
        c.set_map_space("attributes")  # fine without a classifier
        c.set_map_space("classifier")
        assert c.errors[-1] == "no map of classifier features: no classifier for this skeleton (t)"
        assert c.state.map.space == "attributes"
    finally:
        c.worker.close()


# ----------------------------------------------------------------------------------- GL: the map texture
@pytest.mark.gl
def test_map_texture_recolours_by_a_colour_upload_within_budget(gl_ctx, tmp_path):
    """4,096 points: choosing another colouring re-uploads only the colours, and its texture is ready
    within params.RECOLOUR_BUDGET_S; the pixels show the new colours."""
    from PIL import Image

    from explorer.params import RECOLOUR_BUDGET_S
    from explorer.render.map_view import MapRenderer, map_picture

    rng = np.random.default_rng(0)
    n, k = 4096, 8
    labels = rng.integers(0, k, n).astype(np.int32)
    centres = rng.uniform(0.2, 0.8, (k, 2))
    coords = np.clip(centres[labels] + rng.normal(0, 0.05, (n, 2)), 0.05, 0.95)
    m = MapData(rng.normal(size=(n, 4)), np.arange(n), coords, labels, "umap", k)
    pred = np.where(rng.random(n) < 0.75, labels % 3, rng.integers(0, 3, n)).astype(np.int32)
    mm = MapMotion("h", n, list(ACTIONS), pred, None, {"root_speed": (coords[:, 0] * 2.0).astype(np.float32)})
    r = MapRenderer(gl_ctx, (256, 256))
    try:
        r.draw(m.coords, colouring(m, mm, "cluster").colors, size_px=3.0)
        gl_ctx.finish()
        before = dict(r.uploads)
        times = []
        for mode in ("attribute", "action", "attribute"):
            t0 = time.perf_counter()
            cols = colouring(m, mm, mode, "root_speed").colors
            r.draw(m.coords, cols, size_px=3.0)
            gl_ctx.finish()
            times.append(time.perf_counter() - t0)
        assert r.uploads == {"points": before["points"], "colors": before["colors"] + 3}
        assert max(times) <= RECOLOUR_BUDGET_S, times
        img = r.read()  # attribute colouring: root_speed grows with x, so the left is purple, the right yellow
        col = colouring(m, mm, "attribute", "root_speed")
        lit = img.astype(int).sum(-1) > 150
        left, right = img[:, :100][lit[:, :100]], img[:, 156:][lit[:, 156:]]
        assert len(left) and len(right)
        assert left[:, 2].mean() > left[:, 1].mean() * 0.8 and right[:, 0].mean() > left[:, 0].mean()
        assert right[:, 1].mean() > left[:, 1].mean() + 40  # yellow-green on the right
        pic = map_picture(img, col)
        assert pic.shape[1] == 256 and pic.shape[0] > 256
        out = Path(os.environ.get("MODI_MAP_PNG_DIR", tmp_path))
        out.mkdir(parents=True, exist_ok=True)
        Image.fromarray(pic).save(out / "map_attribute.png")
        r.draw(m.coords, colouring(m, mm, "action").colors, size_px=3.0)
        Image.fromarray(map_picture(r.read(), colouring(m, mm, "action"))).save(out / "map_action.png")
    finally:
        r.release()


def test_build_cache_writes_the_map_cache(tiny_ckpt, cache_dir, capsys):
    from explorer.build_cache import main

    assert main(["--ckpt", str(tiny_ckpt), "--n", "64", "--method", "pca", "--k", "3"]) == 0
    assert "map cache (pca, n=64, k=3)" in capsys.readouterr().out
    assert list(cache_dir.glob("map-pca-n64-k3-*.npz"))


def test_a_session_never_writes_into_the_shipped_assets(cache_dir):
    """The shipped generator lives in assets/: its maps are read from there, but a session writes
    new ones to the user's cache; only explorer.build_cache (write_shipped_cache) writes assets/."""
    from explorer.jobs import Session, cache_dirs, write_dirs
    from explorer.requests import MapRequest
    from modi import asset_dir, load_model

    model = load_model()
    dirs = cache_dirs(model.path)
    assert dirs[0].resolve() == asset_dir().resolve() and write_dirs(dirs, shipped=True) == dirs
    assert asset_dir().resolve() not in [d.resolve() for d in write_dirs(dirs)]
    before = sorted(p.name for p in asset_dir().iterdir())
    res = Session(model, embed_server=False).build_map(MapRequest(24, "pca", 3), _Ctx())
    assert res.stage == "final" and not res.from_cache and Path(res.cache_path) == cache_dir
    assert sorted(p.name for p in asset_dir().iterdir()) == before
    assert sorted(p.name.split("-")[1] for p in cache_dir.glob("map-*n24*.npz")) == ["motion", "pca"]
