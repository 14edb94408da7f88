"""Shared fixtures. Real-data tests read ../shared/data/bandai-namco beside the checkout and skip
with a reason when it is absent."""
from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BANDAI = REPO.parent / "shared" / "data" / "bandai-namco"
BANDAI_1 = BANDAI / "Bandai-Namco-Research-Motiondataset-1"
BANDAI_2 = BANDAI / "Bandai-Namco-Research-Motiondataset-2.tar.xz"


def require_bandai():
    if not (BANDAI_1 / "data").is_dir():
        pytest.skip(f"real data not found at {BANDAI_1} (the shared Bandai-Namco data sits beside the checkout)")
    return BANDAI_1 / "data"


@pytest.fixture(scope="session")
def bandai_dir():
    return require_bandai()


@pytest.fixture(scope="session")
def bandai_archive_2():
    """The second Bandai-Namco dataset (a .tar.xz), or None when it is not beside the checkout."""
    return BANDAI_2 if BANDAI_2.exists() else None
