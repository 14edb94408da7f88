"""Files: BVH, safetensors checkpoints, atomic writes, shipped assets, figures."""
