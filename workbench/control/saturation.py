"""The attainable wrench: the controller step's command saturated at what the vehicle can deliver.

The control law (28) computes tau_n with no regard for the actuators; a vehicle's thrusters give
a bounded set of wrenches (for the BlueROV2 Heavy's eight T200: 129.7 N of surge at most).  The
controller step passes tau_n through :func:`saturation_function`, so the command it outputs (and
stores in its input history, and hands to the plant) is one the vehicle can obey
(docs/safety.md, "Commands a vehicle can obey"):

* ``thrusters`` (a vehicle with a thruster table, ``[actuators] tau_limit = "auto"``): the thrusts
  of tau_n by the weighted pseudo-inverse f_0 = P tau_n (P = W^-1 T^T (T W^-1 T^T)^-1); when every
  f_0,i is within its limits tau_n is attainable and stays as it is, bit for bit, with f = f_0
  (the weighted least-norm thrusts, which is what the allocation returns there).  Otherwise the
  allocation (``allocation_function``, called through its public interface) gives thrusts within
  the limits and the command becomes the wrench they achieve, T f.  The allocation runs in a
  branch (``workbench.control.branches.call_if``) taken only there: a step that needs no
  saturation costs one 8 x 6 product, straight-line SX (``saturation_parts``; the controller step
  evaluates it in its own status block).
* ``box`` (a stated limit, ``tau_limit = [..6 values..]``): tau_i clipped to [-tau_limit_i,
  tau_limit_i], each axis on its own.
* no limit (``tau_limit = "none"``, or ``"auto"`` on a vehicle without a thruster table): tau_n as
  the law computed it (range-checked against TAU_LIMIT only).

``saturated`` is 1 when the command was changed: some |tau_sat,i - tau_i| above 1e-9 (1 + |tau|_inf)
(a wrench reproduced by the allocation to round-off, e.g. with thrusters redistributed at their
limits, is not saturated).  A NaN tau passes through (every comparison with NaN is false) and is
caught by the controller step's range test.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.control.allocation import allocation_function, weighted_pinv
from workbench.control.branches import call_if
from workbench.spec.params import VehicleParams

SAT_TOL = 1e-9   # relative change of the command that counts as saturated


@dataclass(frozen=True)
class WrenchLimit:
    """What the command is saturated at: ``kind`` "thrusters" (the table), "box" (tau_max) or "none"."""

    kind: str
    tau_max: np.ndarray | None = None
    vehicle: VehicleParams | None = None
    weights: np.ndarray | None = None
    iterations: int = 0
    options: dict | None = None     # more keyword options of allocation_function (e.g. a float build's)

    @property
    def n_thrusters(self) -> int:
        """Thrusts the saturation outputs (0 unless kind = "thrusters")."""
        return len(self.vehicle.thrusters) if self.kind == "thrusters" else 0

    def describe(self) -> str:
        if self.kind == "thrusters":
            lo, hi = self.vehicle.thrust_limits
            return (f"the wrench of the {self.n_thrusters} thrusters of {self.vehicle.name} "
                    f"(T f, f within [-{float(np.max(-lo)):g}, {float(np.max(hi)):g}] N)")
        if self.kind == "box":
            return "|tau_i| <= [" + ", ".join(f"{v:g}" for v in self.tau_max) + "] (N, N m)"
        return "none (tau as the law computed it, |tau_i| <= TAU_LIMIT)"


def wrench_limit(vehicle: VehicleParams, actuators, allocation: dict | None = None) -> WrenchLimit:
    """The limit an ``ActuatorSpec`` states for ``vehicle`` (see the module docstring);
    ``allocation``: keyword options of ``allocation_function``."""
    tl = actuators.tau_limit
    if isinstance(tl, str):
        if tl == "none" or not vehicle.thrusters:
            return WrenchLimit("none")
        n = len(vehicle.thrusters)
        return WrenchLimit("thrusters", vehicle=vehicle, weights=actuators.weight_vector(n),
                           iterations=int(actuators.iterations), options=dict(allocation or {}))
    return WrenchLimit("box", tau_max=np.asarray(tl, dtype=float))


def saturation_parts(limit: WrenchLimit) -> tuple[ca.Function, ca.Function, ca.Function]:
    """The thruster saturation (``limit.kind`` "thrusters") in its three parts, for a caller that
    evaluates the test inside its own SX block: ``saturate_test(tau) -> (f0, inside)`` (SX: the
    pseudo-inverse thrusts f0 = P tau and 1 when every f0_i is within its limits), and the two
    branches ``(tau, f0) -> (tau_sat, f, n_sat, saturated)``: ``saturate_free`` (tau and f0 as
    they are) and ``saturate_allocated`` (the allocation's thrusts and wrench T f)."""
    veh = limit.vehicle
    T = veh.T
    nf = T.shape[1]
    lo, hi = veh.thrust_limits
    P = ca.DM(weighted_pinv(T, limit.weights))
    ts = ca.SX.sym("tau", 6)
    f0 = ca.mtimes(P, ts)
    inside = ca.sum1((f0 <= ca.DM(hi)) * (f0 >= ca.DM(lo))) >= nf
    test = ca.Function("saturate_test", [ts], [f0, inside], ["tau"], ["f0", "inside"])
    fs = ca.SX.sym("f0", nf)
    free = ca.Function("saturate_free", [ts, fs], [ts, fs, 0, 0], ["tau", "f0"], ["tau_sat", "f", "n_sat", "saturated"])
    alloc = allocation_function(veh, limit.weights, limit.iterations, **(limit.options or {}))
    tb, fb = ca.MX.sym("tau", 6), ca.MX.sym("f0", nf)
    fa, n_sat_a = alloc(tb)
    ta = ca.mtimes(ca.DM(T), fa)
    sat_a = ca.sum1(ca.fabs(ta - tb) > SAT_TOL * (1 + ca.mmax(ca.fabs(tb)))) > 0
    allocated = ca.Function("saturate_allocated", [tb, fb], [ta, fa, n_sat_a, sat_a], ["tau", "f0"],
                            ["tau_sat", "f", "n_sat", "saturated"])
    return test, free, allocated


def saturation_function(limit: WrenchLimit) -> ca.Function:
    """``saturate(tau) -> (tau_sat, f, n_sat, saturated)``: the command saturated at ``limit``, the
    thrusts (n_thrusters entries; an empty output without a thruster table), the thrusters at a
    limit and 1 where the command was changed (module docstring)."""
    tau = ca.MX.sym("tau", 6)
    scale = 1 + ca.mmax(ca.fabs(tau))
    if limit.kind == "thrusters":
        test, free, allocated = saturation_parts(limit)
        f0, inside = test(tau)
        out = call_if("saturate_branch", inside, free, allocated, [tau, f0])
        return ca.Function("saturate", [tau], out, ["tau"], ["tau_sat", "f", "n_sat", "saturated"])
    if limit.kind == "box":
        tm = ca.DM(limit.tau_max)
        # comparisons and selects (no fmin/fmax calls in the C); NaN compares false and passes
        tau_sat = ca.if_else(tau > tm, tm, ca.if_else(tau < -tm, -tm, tau))
        sat = ca.sum1(ca.fabs(tau_sat - tau) > SAT_TOL * scale) > 0
        return ca.Function("saturate", [tau], [tau_sat, ca.MX(0, 1), ca.MX(0), sat],
                           ["tau"], ["tau_sat", "f", "n_sat", "saturated"])
    return ca.Function("saturate", [tau], [tau, ca.MX(0, 1), ca.MX(0), ca.MX(0)],
                       ["tau"], ["tau_sat", "f", "n_sat", "saturated"])
