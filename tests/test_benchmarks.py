"""The speed benchmark runs from a clean checkout (tiny size; its numbers are not checked)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from workbench.base import buildcache as codegen

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.gcc
@pytest.mark.skipif(not codegen.compiler_available(), reason="no C compiler")
def test_closed_loop_benchmark_quick_json(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "closed_loop.py"), "--quick", "--json",
                           "--cache", str(tmp_path / "cache")],
                          capture_output=True, text=True, timeout=900, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    assert set(data) >= {"rows", "ratios", "controller_step_ns"}
    assert set(data["ratios"]) >= {"numpy_over_c", "vm_over_c", "c_over_flop_bound", "sweep_vm_thread_over_c",
                                   "sweep_thread_speedup"}
    engines = {r["engine"] for r in data["rows"]}
    assert engines >= {"numpy-loop", "casadi-loop", "vm", "c", "c-sweep-serial", "vm-sweep-serial"}
    assert any(e.startswith("c-sweep-") and e.endswith("-threads") for e in engines)
    assert any(e.startswith("vm-sweep-") and e.endswith("-threads") for e in engines)
    assert all(r["repeats"] >= 2 and r["median_s"] > 0 for r in data["rows"])
    assert data["numpy_matches"] is True            # the naive baseline simulates the same loop
    assert data["c_vs_vm_max_abs_diff"] <= 1e-10
    assert data["controller_step"]["matches_vm"] is True
    assert data["controller_step_ns"] > 0


@pytest.mark.slow
@pytest.mark.gcc
@pytest.mark.skipif(not codegen.compiler_available(), reason="no C compiler")
def test_the_historic_step_is_built_from_the_commit_before_the_guards(tmp_path):
    # the baseline is that commit's own controller step: no guard state, no stamp input, and its
    # generated C (compiled here) reproduces that commit's CasADi VM
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from historic_step import HistoricStep
    st = HistoricStep(tmp_path, calls=2000, repeats=1)
    assert st.info["function"] == "controller_step" and "guard" not in st.info["inputs"]
    assert "t_s" not in st.info["inputs"] and st.info["inputs"][:4] == ["n", "y", "age", "new"]
    assert st.time()["matches_vm"] is True
