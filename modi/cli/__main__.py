"""``python -m modi.cli`` (what ``torchrun ... -m modi.cli train`` runs)."""
import sys

from modi.cli import main

sys.exit(main())
