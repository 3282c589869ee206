import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))


@pytest.fixture(autouse=True, scope="session")
def _isolated_table_cache(tmp_path_factory):
    """Modal tables cached on disk in a per-run folder, so tests never read a stale cache."""
    os.environ["WISPSIM_CACHE"] = str(tmp_path_factory.mktemp("modal-cache"))
    yield
