"""The model in a child process (explorer.process_worker): same results as the in-process worker,
cancellation and errors relayed, and a killed child reported and started again with its checkpoint."""
from __future__ import annotations

import numpy as np
import pytest
from ctl_helpers import settle

from explorer.controller import Controller
from explorer.jobs import Session, make_worker
from explorer.process_worker import ProcessWorker
from explorer.requests import LoadRequest
from explorer.state import ExplorerState


def _state() -> ExplorerState:
    s = ExplorerState()
    s.map.n, s.map.method, s.map.k = 64, "pca", 3
    s.playback.continuous = False
    return s


@pytest.fixture()
def process_ctl(tiny_ckpt, cache_dir):
    c = Controller(_state(), ProcessWorker(embed_server=False))
    c.load_checkpoint(tiny_ckpt)
    settle(c, timeout=120)
    assert c.model_info is not None and c.motion is not None, c.messages
    yield c
    c.worker.close()
    assert not c.worker.host.proc.is_alive(), "close() ends the child process"


def test_child_process_gives_the_in_process_motion_and_map(process_ctl, tiny_ckpt):
    local = Controller(_state(), make_worker(Session(embed_server=False)))
    local.load_checkpoint(tiny_ckpt)
    settle(local)
    try:
        assert process_ctl.worker.child_pid not in (None, 0)
        assert process_ctl.model_info.hash == local.model_info.hash
        np.testing.assert_allclose(process_ctl.motion.joints, local.motion.joints, atol=1e-4)
        np.testing.assert_allclose(process_ctl.map.coords, local.map.coords, atol=1e-4)
        np.testing.assert_array_equal(process_ctl.map.labels, local.map.labels)
        process_ctl.set_seed(7)
        local.set_seed(7)
        settle(process_ctl)
        settle(local)
        np.testing.assert_allclose(process_ctl.motion.joints, local.motion.joints, atol=1e-4)
    finally:
        local.worker.close()


def test_errors_from_the_child_reach_the_ui(process_ctl, tmp_path):
    bad = tmp_path / "broken.safetensors"
    bad.write_bytes(b"\x08\x00\x00\x00\x00\x00\x00\x00{}")
    process_ctl.load_checkpoint(bad)
    settle(process_ctl)
    assert any("broken.safetensors" in e for e in process_ctl.errors), process_ctl.errors
    assert process_ctl.worker.restarts == 0, "a bad file is an error result, not a dead child"


def test_a_killed_child_is_reported_and_started_again_with_its_checkpoint(process_ctl):
    w = process_ctl.worker
    first_pid = w.child_pid
    before = process_ctl.motion.joints.copy()
    w.kill_child()
    w.host.proc.join(10)
    process_ctl.set_seed(11)  # the next request finds the child dead
    settle(process_ctl, timeout=120)
    assert w.restarts == 1 and w.child_pid != first_pid
    assert any("model process stopped (signal 9)" in e and "started again" in e for e in process_ctl.errors), \
        process_ctl.errors
    # the new child loaded the checkpoint again before serving: the motion for seed 11 arrived
    assert process_ctl.state.latent.seed == 11 and process_ctl.motion is not None
    assert not np.allclose(process_ctl.motion.joints, before)


def test_a_child_killed_during_a_job_ends_that_job_with_an_error(tiny_ckpt):
    w = ProcessWorker(embed_server=False)
    try:
        v = w.submit_request(LoadRequest(str(tiny_ckpt)))
        assert w.wait_idle(120)
        load = [r for r in w.poll() if r.version == v]
        assert load and load[-1].error is None, load
        # a map of many latents runs long enough to be killed in the middle
        from explorer.requests import MapRequest

        v = w.submit_request(MapRequest(4096, "pca", 4))
        import time

        deadline = time.monotonic() + 60
        while "map" not in w.progress and time.monotonic() < deadline:
            time.sleep(0.01)
        w.kill_child()
        assert w.wait_idle(120)
        results = w.poll()
        mine = [r for r in results if r.version == v and r.stage == "final"]
        assert mine and mine[0].error and "lost when the model process stopped" in mine[0].error, results
        assert [r.kind for r in results if r.kind == "worker"] == ["worker"]
        assert w.restarts == 1 and w.host.proc.is_alive()
    finally:
        w.close()
