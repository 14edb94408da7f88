"""Test helpers: the synthetic humanoid (it lives in modi.data.synthetic, benchmarks use it too),
the Bandai skeleton's model parents, and a tiny trainer."""
from modi.data.synthetic import HIP_HEIGHT, NAMES, OFFSETS, PARENTS, walk_arrays, walk_bvh, walk_dataset, walk_text  # noqa: F401

BANDAI_PARENTS = [-1] + [p - 1 for p in PARENTS[2:]]  # the model skeleton: joint_Root folded into Hips
SMALL = dict(width=0.25, latent_dim=32, n_mlp=2)  # a generator small enough for tests


def small_trainer(data, out, resume=False, **tc):
    """A Trainer of the SMALL generator at batch 4 on ``data``, writing to ``out``."""
    from modi.nn.generator import ModelConfig
    from modi.train.gan import TrainConfig, Trainer

    cfg = TrainConfig(batch=4, iters=tc.pop("iters", 4), ckpt_every=1000, sample_every=1000, log_every=1,
                      d_reg_every=2, g_reg_every=2, device="cpu", **tc)
    return Trainer(str(data), str(out), ModelConfig(**SMALL), cfg, resume=resume, progress=False)
