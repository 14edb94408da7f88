"""Training loops: the GAN, its warm start from an export, the encoder, torchrun data parallelism."""
