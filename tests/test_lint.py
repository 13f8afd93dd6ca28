"""The code passes the linter and the type checker configured in pyproject.toml ([tool.ruff], [tool.mypy])."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def test_ruff_finds_nothing():
    result = subprocess.run([str(BIN / "ruff"), "check", "--no-cache", str(ROOT)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]


@pytest.mark.slow  # 75-180 s from an empty cache on 2 cores; seconds once .mypy_cache holds a run
def test_mypy_finds_nothing():
    # The files come from [tool.mypy]: the packages that get installed. Incremental, with the checkout's own cache
    # (.mypy_cache, ignored by git): mypy rechecks what changed and what depends on it, and drops a cache made by
    # another mypy version or other options, so a clean clone checks everything (about 75 s) and a rerun a few.
    result = subprocess.run([str(BIN / "mypy"), "--cache-dir", str(ROOT / ".mypy_cache")], capture_output=True,
                            text=True, cwd=ROOT)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
