"""Test helpers: the synthetic humanoid lives in modi.synthetic (benchmarks use it too)."""
from modi.synthetic import *  # noqa: F401,F403
from modi.synthetic import HIP_HEIGHT, NAMES, OFFSETS, PARENTS, walk_arrays, walk_bvh, walk_dataset, walk_text  # noqa: F401

