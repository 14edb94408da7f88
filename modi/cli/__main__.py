"""``python -m modi.cli`` (what ``torchrun ... -m modi.cli train`` runs)."""
from modi.cli import run

run()
