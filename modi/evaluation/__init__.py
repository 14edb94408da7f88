"""Evaluation: feature-space generation metrics and motion plausibility measures."""
