"""MoDi: unconditional motion synthesis from diverse, unlabeled motion capture."""

__version__ = "0.1.0"
