"""Latent-space tools: attribute directions, the 2-D map of W, and their fitting."""
