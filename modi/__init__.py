"""MoDi: unconditional motion synthesis from diverse, unlabeled motion capture.

The public API. Names load on first use, so ``import modi`` is cheap and pulls in no GL::

    import modi
    model = modi.load_model()                       # the shipped generator
    batch = model.synthesize(model.sample_w([0, 1], truncation=0.7))
    modi.write_bvh("walk.bvh", model.to_bvh(batch, 0))

Subpackages, lowest layer first: ``io`` (files), ``motion`` (skeletons, rotations, the motion
representation), ``nn`` (networks), ``data`` (datasets), ``latent`` (directions, the latent map),
``apps`` (generation, inversion, editing), ``train``, ``evaluation``, ``cli``.
"""
from __future__ import annotations

from importlib import import_module

__version__ = "0.1.0"

# public name -> module that defines it
_EXPORTS = {
    # errors
    "ModiError": "modi.errors", "BVHError": "modi.errors", "SkeletonError": "modi.errors",
    "DataError": "modi.errors", "CheckpointError": "modi.errors", "Cancelled": "modi.errors",
    # files
    "read_bvh": "modi.io.bvh", "write_bvh": "modi.io.bvh", "BVHData": "modi.io.bvh",
    "atomic_write_text": "modi.io.atomic", "atomic_path": "modi.io.atomic",
    "asset_dir": "modi.io.assets", "resolve_checkpoint": "modi.io.assets", "resolve_encoder": "modi.io.assets",
    "encoder_candidates": "modi.io.assets",
    "export_generator": "modi.io.checkpoint",
    # motion
    "Skeleton": "modi.motion.skeleton", "Clip": "modi.motion.representation",
    "bvh_to_clip": "modi.motion.representation", "clip_to_bvh": "modi.motion.representation",
    "clip_to_representation": "modi.motion.representation", "rebase_window": "modi.motion.representation",
    "JointMap": "modi.motion.retarget", "map_joints": "modi.motion.retarget", "read_joint_map": "modi.motion.retarget",
    "retarget_bvh": "modi.motion.retarget",
    "joint_speed_curve": "modi.motion.curves", "root_speed_curve": "modi.motion.curves",
    "foot_height_curve": "modi.motion.curves", "sliding_score": "modi.motion.curves",
    # the model
    "Model": "modi.model", "MotionBatch": "modi.model", "load_model": "modi.model",
    "load_encoder": "modi.nn.encoder", "invert": "modi.nn.encoder",
    # data
    "load_dataset": "modi.data.dataset", "prepare_dataset": "modi.data.dataset",
    # applications
    "generate": "modi.apps.generate", "clean_batch": "modi.apps.footik",
    "clean_feet": "modi.apps.footik", "plant_feet": "modi.apps.footplant",
    "MotionStream": "modi.apps.endless", "seam_jumps": "modi.apps.endless",
    "optimize_wplus": "modi.apps.inversion", "pose_errors": "modi.apps.inversion",
    "frame_errors_cm": "modi.apps.inversion",
    "pad_rep": "modi.apps.clips", "load_clip": "modi.apps.clips", "save_clip": "modi.apps.clips",
    "invert_clip": "modi.apps.clips", "complete": "modi.apps.clips", "inbetween": "modi.apps.clips",
    "reconstruct_clip": "modi.apps.clips", "Reconstruction": "modi.apps.clips", "encode_window": "modi.apps.clips",
    "fuse": "modi.apps.clips", "denoise": "modi.apps.clips", "edit_spatial": "modi.apps.clips",
    # latent space
    "ATTRIBUTES": "modi.latent.attributes", "ATTRIBUTE_ALIASES": "modi.latent.attributes",
    "JointRoles": "modi.latent.attributes", "score_attributes": "modi.latent.attributes",
    "Direction": "modi.latent.directions", "load_directions": "modi.latent.directions",
    "cosine_matrix": "modi.latent.directions",
    "fit_directions": "modi.latent.analysis", "score_latents": "modi.latent.analysis",
    "directions_path": "modi.latent.analysis",
    "MapData": "modi.latent.map", "embed_latents": "modi.latent.map", "cluster_latents": "modi.latent.map",
    "fit_unit_square": "modi.latent.map", "map_cache_key": "modi.latent.map",
    "load_cached_map": "modi.latent.map", "save_cached_map": "modi.latent.map",
    # evaluation
    "load_classifier": "modi.evaluation.classifier", "whole_clip_errors": "modi.evaluation.clip_eval",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'modi' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
