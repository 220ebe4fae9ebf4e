"""Generated C of the automatic Delta Q Functions equals the CasADi VM (DESIGN.md section 5)."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.codegen import STRICT_FLAGS, build_library, compiler_available
from workbench.deltaq import INPUT_NAMES, StepSetting, coefficients_function
from workbench.params import vehicle_preset
from workbench.verify import _renamed, design_cases, discrepancy, random_points

pytestmark = pytest.mark.gcc


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    if not compiler_available():
        pytest.skip("no C compiler")
    veh = vehicle_preset("bluerov2_heavy")
    rng = np.random.default_rng(4)
    _, des, Ml = design_cases(veh, rng)[-1]
    st = StepSetting(veh, des, Ml)
    funcs = [_renamed(coefficients_function(st, p), f"t_coeff_{p.replace('-', '_')}") for p in ("true", "lower-phat")]
    root = tmp_path_factory.mktemp("cg")
    lib = build_library(funcs, "t_deltaq", key_data={"test": 1}, root=root)
    return veh, funcs, lib, root


def test_strict_flags_used(built):
    _, _, lib, _ = built
    for f in ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-O2", "-fPIC"):
        assert f in lib.flags
    assert set(STRICT_FLAGS) <= set(lib.flags)


def test_generated_c_equals_vm(built):
    """Every output of the compiled library equals CasADi's own evaluation to 1e-12 relative."""
    veh, funcs, lib, _ = built
    rng = np.random.default_rng(8)
    worst = 0.0
    for f in funcs:
        cf = lib.functions[f.name()]
        for _ in range(4):
            pts = random_points(veh, 0.1, 1, rng, errors=1e-2)
            pts["x"] = rng.normal(0, 1, (6, 1))
            pts["p_hat"] = rng.normal(0, 5, (6, 1))
            args = [pts[nm] for nm in INPUT_NAMES]
            for i, (a, b) in enumerate(zip(f(*args), cf(*args))):
                worst = max(worst, discrepancy(np.array(a), np.array(b))[1])
                assert np.array(b).shape == np.array(a).shape, (f.name(), f.name_out(i))
    assert worst <= 1e-12


def test_cache_reused_only_on_same_key(built):
    _, funcs, lib, root = built
    again = build_library(funcs, "t_deltaq", key_data={"test": 1}, root=root)
    assert again.cache_hit and again.folder == lib.folder and again.compile_s == 0.0
    other = build_library(funcs[:1], "t_deltaq", key_data={"test": 2}, root=root)
    assert not other.cache_hit and other.folder != lib.folder
