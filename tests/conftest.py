"""Shared fixtures. Tests that read the benchmark files of ../shared/dpomdp/ skip when it is absent."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def shared_dpomdp_dir() -> Path | None:
    """``$HF_SHARED_DIR/dpomdp`` if set, else ``<repo>/../shared/dpomdp``; None when absent."""
    base = Path(os.environ["HF_SHARED_DIR"]) if os.environ.get("HF_SHARED_DIR") else REPO.parent / "shared"
    d = base / "dpomdp"
    return d if d.is_dir() else None


@pytest.fixture
def shared_dpomdp():
    d = shared_dpomdp_dir()
    if d is None:
        pytest.skip("../shared/dpomdp/ is absent (benchmark files are test data kept outside the repo)")
    return d


@pytest.fixture(scope="session", autouse=True)
def compiled_core():
    """Compile the numba core once in the test process before any test starts agents or a
    world (tools/warmup.py): a cold cache would otherwise make every child compile."""
    from tools.warmup import warm_up

    warm_up()


def pytest_collection_modifyitems(config, items):
    """Tests marked ``slow`` run only when ``-m`` selects them (the guide: skipped by default)."""
    if "slow" in (config.getoption("markexpr") or ""):
        return
    skip = pytest.mark.skip(reason="slow test: run with -m slow")
    for item in items:
        if item.get_closest_marker("slow"):
            item.add_marker(skip)
