"""Skeletons, rotations, kinematics and MoDi's motion representation (pure math, no I/O)."""
