"""derivations/: the sympy proof of the root (36) with its factor 1/6, and the LaTeX export."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

sp = pytest.importorskip("sympy")
ROOT = Path(__file__).resolve().parents[1] / "derivations"


def _load(name):
    spec = importlib.util.spec_from_file_location(f"derivations_{name}", ROOT / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_root_with_one_sixth_solves_polynomial_in_R6():
    mod = _load("root_1_6")
    assert mod.polynomial_at_root(6, sigma=1) == 0
    assert mod.polynomial_at_root(6, sigma=-1) == 0


def test_root_without_one_sixth_leaves_five_quarters_delta_over_a():
    mod = _load("root_1_6")
    a, Delta = sp.symbols("a Delta", positive=True)
    res = mod.residual_without_factor(6)
    assert sp.simplify(res - 5 * Delta / (4 * a)) == 0
    assert res != 0


def test_factor_is_one_over_dimension():
    """In R^n the factor is 1/n (1/6 is specific to the 6 DOF)."""
    mod = _load("root_1_6")
    assert mod.polynomial_at_root(3) == 0
    assert mod.polynomial_at_root(3, factor=6) != 0


def test_latex_document_has_every_equation():
    mod = _load("latex")
    doc = mod.latex_document()
    for tag in ("33", "34", "35", "36", "38", "39", "44", "45", "60"):
        assert f"\\tag{{{tag}}}" in doc
    assert "\\underline{M}" in doc and "\\begin{align}" in doc
