import numpy as np
import pytest
import torch
from synth import walk_bvh

from modi.errors import SkeletonError
from modi.io.bvh import format_bvh, parse_bvh, read_bvh_bytes
from modi.motion.normalization import Normalizer
from modi.motion.representation import (
    _source_globals,
    bvh_to_clip,
    clip_to_bvh,
    clip_to_representation,
    rebase_window,
    representation_to_clip,
    representation_to_joints,
    windows,
)
from modi.motion.skeleton import Skeleton


def max_fk_error(src, out, skeleton):
    """Max joint distance (BVH units) between two BVHs on the skeleton's joints, first-frame root aligned."""
    _, p_src = _source_globals(src)
    _, p_out = _source_globals(out)
    p_src = p_src[:, [src.names.index(n) for n in skeleton.names]]
    p_out = p_out[:, [out.names.index(n) for n in skeleton.names]]
    shift = p_src[0, 0] - p_out[0, 0]
    shift[1] = 0.0
    return float(np.linalg.norm(p_src - (p_out + shift), axis=-1).max())


def round_trip(data, skeleton):
    rep = clip_to_representation(bvh_to_clip(data, skeleton))
    back = parse_bvh(format_bvh(clip_to_bvh(representation_to_clip(rep, skeleton), skeleton)))
    return rep, back


def test_representation_layout():
    data = walk_bvh(n_frames=80)
    sk = Skeleton.from_bvh(data)
    rep = clip_to_representation(bvh_to_clip(data, sk))
    j = sk.num_joints
    assert rep.shape == (j + 3, 4, 80)
    q = rep[:j]
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)
    assert np.all(np.sum(q[:, :, 1:] * q[:, :, :-1], axis=1) > 0), "quaternions continuous in time"
    assert rep[j, 0, 0] == 0 and rep[j, 2, 0] == 0, "velocity entity starts at rest"
    assert np.allclose(rep[j, 3], 0) and np.allclose(rep[j + 1:, 1:], 0), "zero padding to K = 4"
    assert set(np.unique(rep[j + 1:, 0])) <= {0.0, 1.0}


def test_round_trip_synthetic_within_1mm():
    data = walk_bvh(n_frames=100, turn=0.6)
    sk = Skeleton.from_bvh(data)
    _, back = round_trip(data, sk)
    assert back.fps == pytest.approx(30.0)
    assert back.num_frames == 100
    assert max_fk_error(data, back, sk) < 0.1  # cm


def test_other_frame_rates_are_resampled_to_30fps():
    d60 = walk_bvh(n_frames=121, fps=60.0, seed=3)
    sk = Skeleton.from_bvh(d60)
    clip = bvh_to_clip(d60, sk)
    assert clip.num_frames == 61  # 2 s at 30 fps
    # every second source frame is a 30 fps frame: FK must agree there
    out = clip_to_bvh(clip, sk)
    _, p_src = _source_globals(d60)
    _, p_out = _source_globals(out)
    idx = [d60.names.index(n) for n in sk.names]
    err = np.linalg.norm(p_src[::2][:, idx] - p_out, axis=-1).max()
    assert err < 0.1


def test_implausible_frame_times_are_refused_before_resampling():
    slow = walk_bvh(n_frames=64)
    slow.frame_time = 30.0  # 64 frames over half an hour: would resample to 56,701 frames
    sk = Skeleton.from_bvh(walk_bvh(n_frames=8))
    with pytest.raises(SkeletonError, match="under 7.5"):
        bvh_to_clip(slow, sk)
    long = walk_bvh(n_frames=64, fps=7.5)
    long.frame_time = 1 / 7.5
    assert bvh_to_clip(long, sk).num_frames == 253  # 8.4 s: upsampled, allowed


def test_contacts_standing_vs_walking():
    data = walk_bvh(n_frames=64)
    data.motion[:] = data.motion[:1]  # freeze: both feet planted
    sk = Skeleton.from_bvh(data)
    assert bvh_to_clip(data, sk).contacts.min() == 1.0
    moving = walk_bvh(n_frames=64)
    moving.motion[:, 8] += np.arange(64) * 10.0  # Hips slide 3 m/s: feet never still
    assert bvh_to_clip(moving, sk).contacts.mean() < 0.1


def test_planted_marks_still_low_joints_only():
    from modi.motion.representation import planted

    n = 40
    pos = np.zeros((n, 2, 3))
    pos[:, 0, 0] = np.arange(n) * 5.0            # slides 5 units a frame (fast for a shin of 40)
    pos[:, 1, 1] = 30.0                           # still, but 30 units above the other's floor
    pos[20:, 1, 1] = 0.0                          # ... then it comes down and stays
    on = planted(pos, shin=40.0)
    assert not on[:, 0].any()
    assert not on[:19, 1].any() and on[21:, 1].all()


def test_mapping_by_name_absorbs_extra_joints_and_names_missing_ones():
    data = walk_bvh(n_frames=40)
    sk = Skeleton.from_bvh(data)
    clip = bvh_to_clip(data, sk)
    # the same clip with joints renamed is rejected, naming the missing joints
    bad = walk_bvh(n_frames=40)
    bad.names = [n.replace("Hand_L", "Wrist_L") for n in bad.names]
    with pytest.raises(SkeletonError, match="Hand_L"):
        bvh_to_clip(bad, sk)
    assert clip.num_frames == 40


def test_windows_and_rebase():
    rep = np.random.default_rng(0).normal(size=(24, 4, 200)).astype(np.float32)
    w = windows(rep, 64, 32)
    assert w.shape == (5, 24, 4, 64)  # floor(200/32) - 1
    np.testing.assert_array_equal(w[1], rep[..., 32:96])
    r = rebase_window(w, 21)
    assert np.all(r[:, 21, 0, 0] == 0) and np.all(r[:, 21, 2, 0] == 0)
    assert windows(rep[..., :50], 64, 32).shape[0] == 0


def test_torch_decoding_is_differentiable():
    data = walk_bvh(n_frames=64)
    sk = Skeleton.from_bvh(data)
    rep = torch.tensor(clip_to_representation(bvh_to_clip(data, sk)), dtype=torch.float64, requires_grad=True)
    joints = representation_to_joints(rep[None], sk)
    assert joints.shape == (1, 64, sk.num_joints, 3)
    joints.sum().backward()
    assert torch.isfinite(rep.grad).all()


def test_normalizer_keeps_contacts_raw():
    data = walk_bvh(n_frames=200)
    sk = Skeleton.from_bvh(data)
    w = windows(clip_to_representation(bvh_to_clip(data, sk)))
    norm = Normalizer.fit(w, sk.num_joints)
    assert np.all(norm.mean[sk.num_joints + 1:] == 0) and np.all(norm.std[sk.num_joints + 1:] == 1)
    np.testing.assert_allclose(norm.denormalize(norm.normalize(w)), w, atol=1e-4)
    t = torch.tensor(w)
    assert torch.allclose(norm.denormalize(norm.normalize(t)), t, atol=1e-4)


@pytest.mark.realdata
def _worst_round_trip_error(reference: bytes, clips: list[tuple[str, bytes]]) -> tuple[float, float]:
    """(worst FK error in BVH units, unit_to_metre) of the round trip of each (name, BVH bytes) on the
    skeleton of the ``reference`` BVH (runs in a worker process)."""
    torch.set_num_threads(1)  # two workers share two cores
    sk = Skeleton.from_bvh(read_bvh_bytes(reference, "reference.bvh"))
    worst = 0.0
    for name, raw in clips:
        data = read_bvh_bytes(raw, name)
        worst = max(worst, max_fk_error(data, round_trip(data, sk)[1], sk))
    return worst, sk.unit_to_metre


def test_round_trip_every_bandai_clip_within_1mm(bandai_dir, bandai_archive_2):
    """BVH -> representation -> BVH keeps FK joint positions within 1 mm on every clip (both
    datasets), checked in batches on two worker processes."""
    import multiprocessing
    import tarfile
    from concurrent.futures import ProcessPoolExecutor

    def clips():
        for f in sorted(bandai_dir.glob("*.bvh")):
            yield f.name, f.read_bytes()
        if bandai_archive_2 is not None:
            with tarfile.open(bandai_archive_2) as tf:
                for m in tf:
                    if m.isfile() and m.name.endswith(".bvh"):
                        yield m.name, tf.extractfile(m).read()

    reference = sorted(bandai_dir.glob("*.bvh"))[0].read_bytes()
    n, batch, futures = 0, [], []
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        for clip in clips():
            batch.append(clip)
            n += 1
            if len(batch) == 64:
                futures.append(pool.submit(_worst_round_trip_error, reference, batch))
                batch = []
        if batch:
            futures.append(pool.submit(_worst_round_trip_error, reference, batch))
        results = [f.result() for f in futures]
    worst, unit_to_metre = max(r[0] for r in results), results[0][1]
    assert n > 100
    assert worst * unit_to_metre < 1e-3, f"worst FK error {worst * 10:.3f} mm over {n} clips"
