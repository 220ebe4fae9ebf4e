"""Shared fixtures: packaged scenarios and vehicle presets (cheap to build, so function scope)."""

from __future__ import annotations

import os

import matplotlib
import pytest

matplotlib.use("Agg")

from workbench.params import PRESETS, vehicle_preset  # noqa: E402
from workbench.scenario import load_scenario  # noqa: E402


@pytest.fixture(params=sorted(PRESETS))
def vehicle(request):
    return vehicle_preset(request.param)


@pytest.fixture
def case_study():
    return load_scenario("paper-case-study")


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    """Generated code of the tests goes to one session-wide temporary cache, never ~/.cache."""
    if "UUVWB_CACHE" not in os.environ:
        monkeypatch.setenv("UUVWB_CACHE", str(tmp_path_factory.getbasetemp() / "codegen-cache"))
