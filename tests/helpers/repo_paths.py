"""Paths the tests share, wherever a test file sits under tests/: the repository root, tests/ itself and
the committed test data (tests/data)."""

from __future__ import annotations

from pathlib import Path

TESTS_DIR = Path(__file__).resolve().parents[1]
REPO_ROOT = TESTS_DIR.parent
TESTS_DATA = TESTS_DIR / "data"
