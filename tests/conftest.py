"""Shared test helpers."""

from __future__ import annotations

import importlib.util
import os
import tempfile
from pathlib import Path
from types import ModuleType

import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def pytest_configure(config: pytest.Config) -> None:
    """Racing lines go to a cache folder of this test session, not the user's (a stale entry
    there must not decide a test); pytest-xdist's workers inherit the folder."""
    if "MJRACE_CACHE_DIR" not in os.environ:
        os.environ["MJRACE_CACHE_DIR"] = tempfile.mkdtemp(prefix="mjrace-test-cache-")


@pytest.fixture
def load_script():
    """``load_script("name")``: the module ``scripts/name.py`` (the scripts are not a package)."""

    def load(name: str) -> ModuleType:
        spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod

    return load
