"""What a trained model is for: generation, inversion and the encoder's clip applications."""
