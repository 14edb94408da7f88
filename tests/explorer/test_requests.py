"""Typed worker payloads (explorer.requests): plain frozen data that pickles, one type per job kind,
and a job handed anything else answers with an error naming both types."""
from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

from explorer import params as P
from explorer import requests as R
from explorer.jobs import Session, make_worker
from modi import ModiError, MotionBatch

SPEC = {"view": "single", "psi": 0.7, "edit": {"steps": {}, "slots": None}}


def requests() -> list:
    batch = MotionBatch(*(np.zeros((1, 2), np.float32) for _ in range(5)))
    return [R.LoadRequest("m.safetensors"), R.MotionRequest(SPEC), R.MapRequest(96, "pca", 4),
            R.ImportRequest("/clips/walk.bvh", 10), R.ImportRequest("/clips/walk.bvh", 0, encode=False),
            R.ExportRequest("out.bvh", 0, batch), R.ExportRequest("out.bvh"), R.CurveRequest("root_speed", SPEC, 3.0),
            R.DirectionsRequest()]


def test_one_frozen_plain_request_type_per_job_kind():
    kinds = set(make_worker(Session(embed_server=False)).handlers)
    assert set(R.REQUEST_TYPES) == kinds
    for kind, cls in R.REQUEST_TYPES.items():
        assert cls.kind == kind and dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen
    req = R.LoadRequest("a")
    with pytest.raises(dataclasses.FrozenInstanceError):
        req.path = "b"
    assert R.ImportRequest("x").steps == P.OPT_STEPS.default and R.DirectionsRequest().n == P.DIRECTIONS_N.default
    assert R.CurveRequest("d", SPEC, 1.0).steps == P.CURVE_STEPS.default


def test_requests_and_results_pickle():
    for req in requests():
        back = pickle.loads(pickle.dumps(req))
        assert type(back) is type(req) and back.kind == req.kind
        if not isinstance(req, R.ExportRequest):  # (numpy arrays compare element-wise)
            assert back == req
    info = R.ClipInfo("/clips/walk.bvh", "walk.bvh", 100, 120, 36.0)
    cos = np.eye(1)
    results = [
        info, R.ImportResult(info, 0, np.zeros((3, 4), np.float32), "encoder"),
        R.CurveResult("d", "root_speed", np.linspace(-1, 1, 9), np.zeros(9), [0, 3], "key"),
        R.DirectionSet("x", ["d"], {"d": "root_speed"}, {"d": 3.0}, {}, {}, {}, cos),
        R.ModelInfo("m", "abc", ["Hips"], np.array([-1]), (0, 0), 3, 4, None, np.zeros((1, 3))),
        R.MotionResult({}, *(np.zeros((1, 2, 1, 3)) for _ in range(2)), np.zeros((1, 2)), np.zeros(1), ["main"],
                     np.zeros((1, 3, 4)), np.zeros((3, 4))),
    ]
    for res in results:
        assert type(pickle.loads(pickle.dumps(res))) is type(res)
    assert info.max_start == 36


def test_expect_names_the_kind_and_both_types():
    req = R.MapRequest(16, "pca", 2)
    assert R.expect("map", req) is req
    with pytest.raises(ModiError, match=r"worker: a 'map' job takes a MapRequest, got dict"):
        R.expect("map", {"n": 16, "method": "pca", "k": 2})
    with pytest.raises(ModiError, match="takes a LoadRequest, got MapRequest"):
        R.expect("load", req)


def test_a_job_given_the_wrong_payload_fails_with_a_clear_error():
    w = make_worker(Session(embed_server=False))
    try:
        v1 = w.submit("load", "model.safetensors")  # the old untyped payload
        v2 = w.submit("directions", {"n": 2000})
        assert w.wait_idle(30)
        v3 = w.submit_request(R.DirectionsRequest(64))  # the right type: fails later, for want of a model
        assert w.wait_idle(30)
        errors = {r.version: r.error for r in w.poll()}
        assert w.ran["directions"] == [v2, v3]
    finally:
        w.close()
    assert errors[v1] == "worker: a 'load' job takes a LoadRequest, got str"
    assert errors[v2] == "worker: a 'directions' job takes a DirectionsRequest, got dict"
    assert errors[v3] == "no checkpoint is loaded"
