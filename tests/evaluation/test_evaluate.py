"""End-to-end evaluation commands on a tiny checkpoint, tiny dataset and tiny classifier."""
import json

import numpy as np
import pytest
import torch
from synth import walk_text

from modi.cli import main
from modi.data.dataset import is_test_clip, load_dataset, prepare_dataset
from modi.evaluation.classifier import save_classifier, train_classifier
from modi.evaluation.evaluate import KEYS
from modi.io.checkpoint import load_checkpoint, save_checkpoint
from modi.latent.analysis import (
    calibrate_edit,
    check_direction,
    cluster_scores,
    edit_scores,
    monotonic_fraction,
    purity,
    score_latents,
    store_edit_setting,
)
from modi.latent.directions import load_directions
from modi.model import Model
from modi.nn.generator import ModelConfig
from modi.train.gan import TrainConfig, Trainer


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """(dataset path, checkpoint path, classifier path): 2 labels, train and test clips."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("evaltiny")
    src = root / "clips"
    src.mkdir()
    names, i = {"train": [], "test": []}, 0
    while len(names["train"]) < 8 or len(names["test"]) < 3:
        name = f"ds_{i}"
        split = "test" if is_test_clip(name) else "train"
        if len(names[split]) < (3 if split == "test" else 8):
            names[split].append(name)
        i += 1
    for k, name in enumerate(names["train"] + names["test"]):
        (src / f"{name}.bvh").write_text(walk_text(n_frames=100, seed=k, turn=0.4 * (k % 2)))
        (src / f"{name}.json").write_text(json.dumps({"content": k % 2}))
    data = root / "tiny.npz"
    prepare_dataset([str(src)], str(data), workers=1, progress=False)
    cfg = TrainConfig(batch=4, iters=1, ckpt_every=1000, sample_every=1000, log_every=1, device="cpu")
    tr = Trainer(str(data), str(root / "run"), ModelConfig(width=0.25, latent_dim=32, n_mlp=2), cfg, progress=False)
    tr.step()
    ckpt = tr.save()
    clf = train_classifier(load_dataset(data), epochs=1, batch=16, width=8, min_clips=2, log=lambda s: None)
    clf_path = root / "clf.safetensors"
    save_classifier(clf_path, clf)
    return data, ckpt, clf_path


def _run(capsys, *argv):
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_eval_json_end_to_end(tiny, capsys):
    data, ckpt, clf = tiny
    rc, out, err = _run(capsys, "eval", "--ckpt", ckpt, "--data", data, "--classifier", clf, "--n", 40, "--json")
    assert rc == 0, err
    res = json.loads(out)
    assert set(res) == {"generated", "real"}
    for part in ("generated", "real"):
        for k in KEYS:
            assert np.isfinite(res[part][k]), (part, k, res[part])
    assert res["generated"]["n"] == 40 and res["real"]["n"] == len(load_dataset(data).test)
    assert res["real"]["fid"] >= 0 and 0 <= res["real"]["precision"] <= 1


def test_eval_truncation_zero_gives_one_motion(tiny, capsys):
    """ψ = 0 makes every sample w̄: diversity collapses to 0, and the ψ is reported."""
    data, ckpt, clf = tiny
    rc, out, err = _run(capsys, "eval", "--ckpt", ckpt, "--data", data, "--classifier", clf, "--n", 20,
                        "--truncation", 0, "--json")
    assert rc == 0, err
    res = json.loads(out)["generated"]
    assert res["truncation"] == 0 and res["diversity"] == pytest.approx(0.0, abs=1e-4)
    rc, out, _ = _run(capsys, "eval", "--ckpt", ckpt, "--data", data, "--classifier", clf, "--n", 20, "--json")
    assert json.loads(out)["generated"]["diversity"] > 1e-3


def test_eval_table_with_two_checkpoints_and_plot(tiny, capsys, tmp_path):
    data, ckpt, clf = tiny
    other = tmp_path / "copy.safetensors"
    other.write_bytes(ckpt.read_bytes())
    png = tmp_path / "hist.png"
    rc, out, err = _run(capsys, "eval", "--ckpt", ckpt, "--ckpt", other, "--data", data, "--classifier", clf,
                        "--n", 10, "--plot", png)
    assert rc == 0, err
    assert "real TEST vs TRAIN" in out and str(other) in out and str(ckpt) in out and png.stat().st_size > 0
    rc, out, _ = _run(capsys, "eval", "--ckpt", ckpt, "--ckpt", other, "--data", data, "--classifier", clf,
                      "--n", 10, "--json")
    res = json.loads(out)
    assert set(res) == {str(ckpt), str(other)} and res[str(ckpt)]["generated"] == res[str(other)]["generated"]


def test_eval_refuses_other_skeleton(tiny, capsys, tmp_path):
    data, ckpt, clf = tiny
    tensors, meta = load_checkpoint(ckpt)
    meta["skeleton"]["names"][15] = "Ankle_L"
    bad = tmp_path / "otherskel.safetensors"
    save_checkpoint(bad, tensors, meta)
    rc, _, err = _run(capsys, "eval", "--ckpt", bad, "--data", data, "--classifier", clf, "--n", 8)
    assert rc == 2 and "skeleton differs from the dataset" in err and "Ankle_L" in err


def test_directions_end_to_end_with_cache(tiny, capsys):
    data, ckpt, _ = tiny
    args = ("directions", "--ckpt", ckpt, "--n", 120, "--attr", "right_wrist_verticality", "root_speed",
            "--orthogonalize")
    rc, out, err = _run(capsys, *args)
    assert rc == 0, err
    assert "motions synthesised" in out and "right_wrist_verticality" in out
    path = ckpt.with_name(ckpt.stem + ".directions.safetensors")
    dirs = load_directions(path)
    assert {"right_wrist_verticality", "root_speed", "root_speed.ortho"} <= set(dirs)
    d = dirs["right_wrist_verticality"]
    assert np.linalg.norm(d.normal) == pytest.approx(1.0, abs=1e-5) and 0 <= d.val_accuracy <= 1
    assert abs(dirs["root_speed.ortho"].normal @ d.normal) < 1e-5
    assert d.metadata["params"]["ckpt_hash"] == Model.load(ckpt).hash
    rc, out, _ = _run(capsys, "directions", "--ckpt", ckpt, "--n", 120, "--attr", "right_wrist_verticality")
    assert rc == 0 and "from cached" in out
    # a new attribute reuses the cached scores of every registered attribute (no new synthesis)
    rc, out, _ = _run(capsys, "directions", "--ckpt", ckpt, "--n", 120, "--attr", "right_elbow_angle")
    assert rc == 0 and "from cached" in out and "right_elbow_angle" in load_directions(path)
    assert ckpt.with_name(ckpt.stem + ".attr_scores.npz").is_file()
    # the monotonic check on this direction and attribute runs and reports a fraction
    res = check_direction(Model.load(ckpt), d, "right_wrist_verticality", n=6, radius=2.0)
    assert 0.0 <= res["monotonic"] <= 1.0 and len(res["mean_scores"]) == 7 and res["strict"] <= res["monotonic"]


def test_monotonic_fraction_definition():
    s = np.array([[0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6],      # rising
                  [0, 0.1, 0.05, 0.3, 0.4, 0.5, 0.6],     # one small dip: within tol 0.1
                  [0, 0.3, 0.1, 0.3, 0.4, 0.5, 0.6],      # dip of 0.2: fails
                  [0.2] * 7])                               # flat: no net rise, fails
    assert monotonic_fraction(s, 0.1) == 0.5 and monotonic_fraction(s, 0.0) == 0.25


def test_monotonic_fraction_allows_a_fall_of_exactly_one_quantum():
    """The grad score counts rising windows out of 14: a fall of one count (9/14 -> 8/14) is the
    tolerance 1/14 itself, which floating point makes a hair larger; two counts still fail."""
    one = np.array([[5, 6, 9, 8, 8, 9, 12]]) / 14
    two = np.array([[2, 2, 4, 5, 3, 8, 8]]) / 14
    assert monotonic_fraction(one, 1 / 14) == 1.0 and monotonic_fraction(one, 0.0) == 0.0
    assert monotonic_fraction(two, 1 / 14) == 0.0


def test_purity_and_nmi_on_constructed_labels():
    rng = np.random.default_rng(0)
    centres = rng.normal(0, 20, (4, 16))
    y = np.repeat(np.arange(4), 50)
    x = centres[y] + rng.normal(0, 0.5, (200, 16))
    assert purity(y, y) == 1.0 and purity(np.zeros(200), y) == 0.25
    r = cluster_scores(x, {"true": y, "noise": rng.integers(0, 4, 200)}, k=4)
    assert r["true"]["purity"] == 1.0 and r["true"]["nmi"] == pytest.approx(1.0)
    assert r["true"]["chance_nmi"] < 0.1 and r["noise"]["nmi"] < 0.1 and sum(r["cluster_sizes"]) == 200


def test_eval_clusters_cli(tiny, capsys, tmp_path):
    data, ckpt, clf = tiny
    rc, out, err = _run(capsys, "eval-clusters", "--ckpt", ckpt, "--classifier", clf, "--n", 24, "--k", 3, "--json")
    assert rc == 0, err
    g = json.loads(out)["generated"]
    assert g["k"] == 3 and sum(g["cluster_sizes"]) == 24
    assert 0 < g["predicted"]["purity"] <= 1 and 0 <= g["predicted"]["nmi"] <= 1


@pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")
def test_eval_clusters_with_encoder(tiny, capsys, tmp_path):
    enc = pytest.importorskip("modi.nn.encoder")
    if not all(hasattr(enc, f) for f in ("build_encoder", "save_encoder", "invert")):
        pytest.skip("modi.nn.encoder lacks build_encoder/save_encoder/invert")
    data, ckpt, clf = tiny
    model = Model.load(ckpt)
    path = tmp_path / "enc.safetensors"
    enc.save_encoder(path, enc.build_encoder(model), model)   # untrained: returns w̄ + small offsets
    base = ("eval-clusters", "--ckpt", ckpt, "--classifier", clf, "--data", data, "--n", 24, "--k", 2)
    rc, out, err = _run(capsys, *base, "--encoder", path, "--json")
    assert rc == 0, err
    r = json.loads(out)["encoded_test"]
    assert r["n"] == len(load_dataset(data).test) and {"predicted", "true"} <= set(r)
    rc, _, err = _run(capsys, *base, "--encoder", tmp_path / "missing.safetensors")
    assert rc == 2 and "missing.safetensors" in err


def test_train_classifier_cli(tiny, capsys, tmp_path):
    data, _, _ = tiny
    out = tmp_path / "c.safetensors"
    rc, text, err = _run(capsys, "train-classifier", "--data", data, "--out", out, "--epochs", 1, "--width", 8,
                         "--batch", 16, "--min-clips", 2)
    assert rc == 0, err
    assert "test accuracy" in text and out.is_file()
    from modi.evaluation.classifier import load_classifier
    assert load_classifier(out).meta["data"] == str(data)


def test_slot_edits_and_calibration(tiny, capsys, tmp_path):
    """Edits on all slots equal an edit in W; an empty slot range moves nothing; calibration picks
    the best grid cell and stores it with the direction, where the check then finds it."""
    data, ckpt, _ = tiny
    local = tmp_path / "g.safetensors"
    local.write_bytes(ckpt.read_bytes())
    attr = "right_wrist_verticality"
    rc, _, err = _run(capsys, "directions", "--ckpt", local, "--n", 120, "--attr", attr)
    assert rc == 0, err
    model = Model.load(local)
    d = load_directions(local.with_name("g.directions.safetensors"))[attr]
    w = model.sample_w([5, 6, 7], 1.0)
    s_all = edit_scores(model, w, d, attr, 2.0, steps=3)
    n_hat = torch.as_tensor(d.normal)
    direct = score_latents(model, torch.cat([w + a * n_hat for a in (-2.0, 0.0, 2.0)]), [attr])[attr]
    np.testing.assert_allclose(s_all, direct.reshape(3, 3).T, atol=1e-5)
    still = edit_scores(model, w, d, attr, 2.0, steps=3, slots=(0, 0))
    np.testing.assert_allclose(still, still[:, :1].repeat(3, 1), atol=1e-6)
    calib = calibrate_edit(model, d, attr, n=6, radii=[1.0, 3.0], slot_ends=[2, model.n_latent])
    assert len(calib["grid"]) == 4
    best = max(calib["grid"], key=lambda row: (row[2], row[3]))
    assert calib["slots"] == [0, best[0]] and calib["radius"] == best[1] and calib["monotonic"] == best[2]
    store_edit_setting(local, attr, calib)
    stored = load_directions(local.with_name("g.directions.safetensors"))[attr]
    assert stored.metadata["edit_slots"] == calib["slots"] and stored.metadata["edit_radius"] == best[1]
    assert stored.metadata["edit_radius_r0"] == d.metadata["edit_radius"]
    np.testing.assert_array_equal(stored.normal, d.normal)
    res = check_direction(model, stored, attr, n=4, slots=tuple(stored.metadata["edit_slots"]))
    assert res["radius"] == best[1] and res["slots"] == calib["slots"]


def test_gradient_direction_end_to_end(tiny, capsys, tmp_path):
    """`modi directions --gradient --check`: '<attr>.grad' is the mean unit gradient of the smooth score
    (it raises that score on average), measured like the SVM normal and checked beside it."""
    from modi.latent.attributes import JointRoles
    from modi.latent.gradient_direction import mean_unit_gradient, soft_gradual_right_arm_lift

    data, ckpt, _ = tiny
    local = tmp_path / "g.safetensors"
    local.write_bytes(ckpt.read_bytes())
    grad = "gradual_right_arm_lift"
    rc, out, err = _run(capsys, "directions", "--ckpt", local, "--n", 120, "--attr", grad, "--gradient",
                        "--gradient-n", 8, "--check", "--check-n", 4, "--calibrate-n", 4)
    assert rc == 0, err
    dirs = load_directions(local.with_name("g.directions.safetensors"))
    g = dirs[grad + ".grad"]
    assert g.attr == grad and g.metadata["method"] == "gradient" and g.metadata["n_gradient"] == 8
    assert g.metadata["params"] == dirs[grad].metadata["params"] and 0 <= g.val_accuracy <= 1
    assert np.linalg.norm(g.normal) == pytest.approx(1.0, abs=1e-5) and "edit_slots" in g.metadata
    assert f"check {grad}.grad (calibrated setting)" in out and f"check {grad} (calibrated setting)" in out
    model = Model.load(local)
    np.testing.assert_allclose(g.normal, mean_unit_gradient(model, grad, n=8), atol=1e-6)
    # a small step along it raises the smooth score of the latents it was averaged over, on average
    roles = JointRoles.from_names(model.skeleton.names)
    from modi.latent.gradient_direction import GRADIENT_SEED
    w = model.sample_w(GRADIENT_SEED + np.arange(8), 1.0)
    n_hat = torch.as_tensor(g.normal)

    def soft(x):
        rep = model.normalizer.denormalize(model.G.synthesis(model.G.broadcast(x)))
        from modi.motion.representation import representation_to_joints
        return soft_gradual_right_arm_lift(representation_to_joints(rep, model.skeleton), roles)

    with torch.no_grad():
        assert float((soft(w + 0.05 * n_hat) - soft(w - 0.05 * n_hat)).mean()) > 0
    # a later --check finds the stored twin without --gradient
    rc, out, _ = _run(capsys, "directions", "--ckpt", local, "--n", 120, "--attr", grad, "--check", "--check-n", 4)
    assert rc == 0 and f"check {grad}.grad (calibrated setting)" in out


def test_path_direction_end_to_end(tiny, capsys, tmp_path):
    """`modi directions --gradient --path --check`: '<attr>.path' is a W+ direction (L, D) at norm √L,
    started from '.grad', measured like the SVM, calibrated around its trained radius and checked."""
    data, ckpt, _ = tiny
    local = tmp_path / "p.safetensors"
    local.write_bytes(ckpt.read_bytes())
    grad = "gradual_right_arm_lift"
    rc, out, err = _run(capsys, "directions", "--ckpt", local, "--n", 120, "--attr", grad, "--gradient",
                        "--gradient-n", 8, "--path", "--path-iters", 3, "--path-radius", 2, "--check",
                        "--check-n", 4, "--calibrate-n", 4)
    assert rc == 0, err
    model = Model.load(local)
    dirs = load_directions(local.with_name("p.directions.safetensors"))
    p = dirs[grad + ".path"]
    assert p.normal.shape == (model.n_latent, model.latent_dim)
    assert np.linalg.norm(p.normal) == pytest.approx(np.sqrt(model.n_latent), rel=1e-5)
    md = p.metadata
    assert md["method"] == "path" and md["init"] == "gradient" and md["path_radius"] == 2.0
    assert md["params"] == dirs[grad].metadata["params"] and 0 <= p.val_accuracy <= 1
    assert md["edit_radius"] == 2.0 and md["edit_slots"] == [0, model.n_latent] and "calibration" not in md
    assert f"check {grad}.path (trained setting), r = 2.00" in out and "W+ path direction" in out
    # --recalibrate chooses its setting on a grid around the trained radius, like the others'
    rc, out, err = _run(capsys, "directions", "--ckpt", local, "--n", 120, "--attr", grad, "--check", "--check-n", 4,
                        "--calibrate-n", 4, "--recalibrate")
    assert rc == 0, err
    md = load_directions(local.with_name("p.directions.safetensors"))[grad + ".path"].metadata
    assert md["edit_radius"] in {round(k * 2.0, 3) for k in (0.6, 0.8, 1.0, 1.2)} and "calibration" in md
    assert f"check {grad}.path (calibrated setting)" in out
    s = edit_scores(model, model.sample_w(np.arange(3), 1.0), p, grad, 2.0)
    assert s.shape == (3, 7) and np.isfinite(s).all()


def test_path_optimisation_lowers_its_objective_and_the_keep_term_holds_the_body(tiny):
    """On fixed latents the optimised W+ direction scores a lower path loss than its start; a large
    keep weight moves the joints outside the right arm less than none does."""
    from modi.latent.path_direction import kept_joints, optimise_path_direction, path_objective

    _, ckpt, _ = tiny
    model = Model.load(ckpt)
    torch.manual_seed(0)
    names = model.skeleton.names
    keep = kept_joints(model.skeleton, "gradual_right_arm_lift")
    assert sorted(set(range(len(names))) - set(keep)) == sorted(
        names.index(n) for n in ("Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R"))
    init = np.random.default_rng(0).standard_normal(model.latent_dim)
    w = model.sample_w(5 + np.arange(8), 1.0)

    def loss(n, keep_weight):
        with torch.no_grad():
            return path_objective(model, "gradual_right_arm_lift", torch.as_tensor(n), w, 2.0,
                                  keep_weight=keep_weight)

    start = np.broadcast_to(init, (model.n_latent, model.latent_dim)).astype(np.float32)
    n_free, _ = optimise_path_direction(model, "gradual_right_arm_lift", init, radius=2.0, iters=25, batch=8,
                                        keep_weight=0.0, seed=5)
    assert float(loss(n_free, 0.0)[0]) < float(loss(start, 0.0)[0])
    n_kept, _ = optimise_path_direction(model, "gradual_right_arm_lift", init, radius=2.0, iters=25, batch=8,
                                        keep_weight=1e4, seed=5)
    assert loss(n_kept, 0.0)[1]["keep_rms_m"] < loss(n_free, 0.0)[1]["keep_rms_m"]
    from modi.errors import ModiError
    with pytest.raises(ModiError, match="odd number of steps"):   # the middle step must be the unedited motion
        optimise_path_direction(model, "gradual_right_arm_lift", init, steps=6, iters=1)
