import math

import numpy as np
import pytest
import torch

from modi.data.synthetic import synthetic_dataset
from modi.errors import CheckpointError, ModiError, SkeletonError
from modi.evaluation.classifier import (
    Classifier,
    ClassifierConfig,
    load_classifier,
    rotate_y,
    save_classifier,
    select_labels,
    train_classifier,
    windows_to_joints,
)


@pytest.fixture(scope="module")
def labelled():
    """Synthetic walks, two content labels (straight vs turning), a few windows moved to test."""
    ds = synthetic_dataset(n_clips=8, n_frames=128)
    ds.clip_content = (np.arange(8) % 2).astype(np.int32)
    ds.meta["content_names"] = ["even", "odd"]
    test = np.isin(ds.train_clip, [6, 7])
    ds.test, ds.test_clip = ds.train[test], ds.train_clip[test]
    ds.train, ds.train_clip = ds.train[~test], ds.train_clip[~test]
    return ds


def test_shapes_and_heading_invariance():
    torch.manual_seed(0)
    clf = Classifier(ClassifierConfig(n_joints=21, n_classes=5, hip_l=13, hip_r=17, width=16)).eval()
    x = torch.randn(3, 64, 21, 3)
    feat, logits = clf(x)
    assert feat.shape == (3, 256) and logits.shape == (3, 5)
    # canonical heading: rotating the whole motion about Y (and moving it) changes nothing
    moved = rotate_y(x, torch.tensor([0.3, 2.0, -1.0])) + torch.tensor([1.0, 0.0, -2.0])
    f2, _ = clf(moved)
    assert torch.allclose(feat, f2, atol=1e-4)
    with pytest.raises(ModiError, match="expects joints"):
        clf(torch.randn(2, 64, 20, 3))


def test_windows_to_joints_metres(labelled):
    j = windows_to_joints(labelled.train[:4], labelled.skeleton)
    assert j.shape == (4, 64, 21, 3) and j.dtype == np.float32
    assert 0.5 < j[:, :, 0, 1].mean() < 1.2          # hips ~0.94 m above the ground


def test_select_labels_drops_rare_classes():
    y = np.array([0, 0, 0, 1, 1, 2])
    clips = np.array([0, 1, 2, 3, 3, 4])
    keep, drop = select_labels(y, clips, ["a", "b", "c"], min_clips=2)
    assert keep == [0] and drop == [1, 2]


def test_train_smoke_and_save_load_round_trip(labelled, tmp_path):
    torch.set_num_threads(1)
    clf = train_classifier(labelled, epochs=1, batch=16, width=8, min_clips=2, log=lambda s: None)
    m = clf.meta
    assert m["labels"] == ["even", "odd"] and 0.0 <= m["test_accuracy"] <= 1.0
    assert m["input"]["joints"] == list(labelled.skeleton.names) and m["n_test"] == len(labelled.test)
    path = tmp_path / "clf.safetensors"
    save_classifier(path, clf)
    assert [p.name for p in tmp_path.iterdir()] == ["clf.safetensors"]   # no temp file left
    back = load_classifier(path)
    assert back.labels == ["even", "odd"] and back.meta["test_accuracy"] == m["test_accuracy"]
    x = windows_to_joints(labelled.test, labelled.skeleton)
    f1, l1 = clf.embed(x)
    f2, l2 = back.embed(x)
    assert f1.shape == (len(x), 256) and np.allclose(f1, f2, atol=2e-2 * (1 + np.abs(f1).max()))
    assert (l1.argmax(1) == l2.argmax(1)).mean() > 0.9
    back.check_joints(labelled.skeleton.names)
    with pytest.raises(SkeletonError):
        back.check_joints(list(labelled.skeleton.names[:-1]) + ["Other"])
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(path.read_bytes()[:100])
    with pytest.raises(CheckpointError, match="bad.safetensors"):
        load_classifier(bad)
    with pytest.raises(CheckpointError, match="no such"):
        load_classifier(tmp_path / "missing.safetensors")


def test_rotate_y_is_a_rotation():
    p = torch.tensor([[[1.0, 2.0, 0.0]]])
    q = rotate_y(p, torch.tensor([math.pi / 2]))
    assert torch.allclose(q, torch.tensor([[[0.0, 2.0, -1.0]]]), atol=1e-6)
