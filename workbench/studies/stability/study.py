"""The study: one analysed cell (:func:`analyse_cell`), the grid (:class:`StabilityPlan`), the
boundaries d*(h) and h*(d), the saved record (:class:`StabilityStudy`) and :func:`run_stability`."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar

import numpy as np

from workbench.base.records import Provenance, Record, record
from workbench.control.variants import apply_controller_variant
from workbench.spec.specs import Scenario, check_grid
from workbench.studies.stability.certificates import certificate_for_cell, indirect_certificate
from workbench.studies.stability.comparison import (agreement, mean_square_agreement, settling_agreement,
                                                    settling_budget, with_seed_shares, with_settling)
from workbench.studies.stability.jitter import jsr_bounds, switched_modes
from workbench.studies.stability.linearisation import (LoopJacobian, analysis_design, block_indices, fixed_point,
                                                       has_root, spectrum, stable_prefix, state_labels)
from workbench.studies.stability.ltv import ltv_profile, manoeuvre_growth, nominal_run_scenario
from workbench.studies.stability.mean_square import ms_spectral_radius, random_link
from workbench.studies.stability.operating_point import cell_run_scenario, operating_points
from workbench.studies.stability.region import cell_region

def analyse_cell(lj: LoopJacobian, d: int, controller: str, labels: list | None = None, *,
                 certify: bool = False, jsr_length: int = 0, jsr_sdp: str = "auto",
                 jsr_sdp_max_states: int = 32, jsr_sdp_time_s: float = 60.0,
                 run_scenario: Scenario | None = None, region: bool = False,
                 region_rigorous: bool = False, link: tuple | None = None) -> dict[str, Any]:
    """One (h, d) cell: fixed point, spectral radius of the linearisation (U as states and U
    frozen when the controller adapts), dominant mode, fixed-point offset, the certificate
    (:mod:`.certificates`: ``indirect`` for a smooth law, ``sector LMI`` for the root law).

    ``operating_point`` names the point of the headline figures: ``fixed point`` (U constant) or
    ``leakage fixed point`` (an adaptive law with leakage).  For an adaptive law the cell also
    gets ``operating_points`` (:func:`.operating_point.operating_points`: with ``run_scenario``,
    the end of a run of it with U frozen and with adaptation on), ``spectral_radius_loop`` (the
    loop's own modes, the leakage floor split off) and ``leakage`` (how long the leakage takes).
    ``region``: a region of attraction at that point for a cell certified by the indirect method
    (a smooth law; :func:`.region.cell_region`: the sampled level of a quadratic Lyapunov function, radii in m
    and rad; None elsewhere).  ``link``: (DelaySpec, NoiseSpec) of the scenario's link: the cell gets
    ``ms_spectral_radius`` (:mod:`.mean_square`: the second-moment radius of the loop as a Markov
    jump linear system under that delay distribution and losses; rho^2 for a constant delay
    without losses) and ``mean_square`` (its modes, states, method, time); an adaptive law also
    ``ms_spectral_radius_U_frozen``, the same radius with U held at the operating point (the loop
    that moves the position and attitude error; None for a law with U fixed)."""
    t0 = time.perf_counter()
    labels = state_labels(lj.layout) if labels is None else labels
    sc = lj.loop.scenario
    adapts = sc.controller.adaptation != "off"
    fp = fixed_point(lj, d)
    full = spectrum(fp.A, fp.core, fp.decoupled, labels)
    frozen = spectrum(fp.A, fp.core, fp.decoupled, labels, exclude_blocks=("U",)) if adapts else full
    rho = full["spectral_radius"]
    x = lj.layout.get(fp.z, "x").ravel()
    ref = np.asarray(sc.reference.start, dtype=float)
    d_cell = float(d) if sc.delay.seconds else int(d)   # a delay in seconds: d = T_d / h, real
    cell = {"controller": controller, "h": float(sc.controller.h), "d": d_cell, "T_d": float(sc.controller.h * d),
            "spectral_radius": rho, "margin": 1.0 - rho, "stable": bool(rho < 1.0), "certified": None,
            "spectral_radius_U_frozen": frozen["spectral_radius"],
            "spectral_radius_U_states": full["spectral_radius"] if adapts else None,
            "adapts": adapts, "dominant": {k: full[k] for k in ("eigenvalue", "dof", "part", "block", "part_share",
                                                                  "decoupled")},
            "dominant_U_frozen": {k: frozen[k] for k in ("eigenvalue", "dof", "part", "block")},
            "states": full["states"], "neutral_modes": full["neutral_modes"],
            "fixed_point": {"position_offset_m": float(np.linalg.norm(x[:3] - ref[:3])),
                            "attitude_offset_rad": float(np.linalg.norm(x[3:6] - ref[3:6])),
                            "iterations": fp.iterations, "residual": fp.residual,
                            "jacobian_evaluations": fp.jacobian_evals,
                            "U_norm": float(np.linalg.norm(lj.layout.get(fp.z, "U")))},
            "wall_time_s": 0.0}
    cell["law"] = ("vertex" if getattr(sc.controller, "tau2_law", "root") == "vertex" else "root")
    root_law = cell["law"] == "root" and lj.root_sign != "none"
    leaky = adapts and float(sc.controller.leakage) > 0
    cell["operating_point"] = "leakage fixed point" if leaky else "fixed point"
    if adapts:
        cell.update(operating_points(lj, fp, int(d), labels, run_scenario, leak=full, frozen=frozen))
    if root_law:
        cell["certificate"] = {"certified": None, "method": "sector LMI", "reason": "not computed (--no-certificate)"}
        if certify:
            cell.update(certificate_for_cell(lj, fp, full))
    else:
        cell["certificate"] = indirect_certificate(rho, full["neutral_modes"], smooth=True,
                                                   operating_point=cell["operating_point"], residual=fp.residual)
        cell["certified"] = cell["certificate"]["certified"]
    amp = min(int(sc.delay.amplitude), int(d)) if sc.delay.pattern != "none" else 0
    mode_cache: dict = {}          # the cell's mode Jacobians, shared by the jitter bounds and the mean square
    if jsr_length and amp > 0:
        mats, _ = switched_modes(lj, fp, int(d), amp, cache=mode_cache)
        cell["jsr"] = jsr_bounds(mats, int(d), amp, int(jsr_length), sdp=jsr_sdp, sdp_max_states=jsr_sdp_max_states,
                                 sdp_time_s=jsr_sdp_time_s)
        cell["jsr"]["amplitude"] = amp
    else:
        cell["jsr"] = None
    # mean-square stability under the link's distribution (delays in whole periods only)
    cell["ms_spectral_radius"], cell["mean_square_stable"], cell["mean_square"] = None, None, None
    cell["ms_spectral_radius_U_frozen"] = None
    if link is not None and not sc.delay.seconds:
        ms = ms_spectral_radius(lj, fp, int(d), link[0], link[1], cache=mode_cache)
        if ms is not None:
            cell["ms_spectral_radius"] = ms["ms_spectral_radius"]
            cell["mean_square_stable"] = ms["mean_square_stable"]
            cell["mean_square"] = ms
            if adapts:          # the same chain with U held at the operating point (the error's loop)
                fro = ms_spectral_radius(lj, fp, int(d), link[0], link[1], cache=mode_cache,
                                         hold=block_indices(lj.layout, ("U",)))
                cell["ms_spectral_radius_U_frozen"] = fro["ms_spectral_radius"]
                ms["U_frozen"] = {k: fro[k] for k in ("ms_spectral_radius", "method", "states", "wall_time_s")}
    # constant-delay verdict and the jitter's necessary condition together
    cell["stable_switched"] = bool(cell["stable"] and (cell["jsr"] is None or cell["jsr"]["lower"] < 1.0))
    if region:
        cell["region"] = None
        # the analysed map is the law's own only for a smooth law (the root law's leaves the root out)
        if cell.get("certified") and cell["certificate"].get("method") == "indirect":
            reg = cell_region(lj, fp, rigorous=region_rigorous)
            reg["operating_point"] = cell["operating_point"]
            cell["region"] = {k: v for k, v in reg.items() if not k.startswith("_")}
    cell["_fp"] = fp
    cell["wall_time_s"] = time.perf_counter() - t0
    return cell


# ------------------------------------------------------------------ the study
@dataclass(frozen=True)
class StabilityPlan:
    """The grid of the study: sampling periods h, constant sensor delays d, controller variants.
    D_max (history length) is that of a sweep over the same delays (2 max d + d_a + 1), so the
    linearised Function is the one the sweep simulates."""

    h: tuple[float, ...]
    delay_steps: tuple[int, ...] = ()
    controllers: tuple[str, ...] = ("fixed-zero", "fixed-ustar", "default")
    certify: bool = True
    jsr_length: int | None = None      # product length for the jitter bound; None: 4 when the scenario jitters; 0: none
    jsr_sdp: str = "auto"              # the SDP upper bound: "auto" (when the lower bound is < 1), "always", "off"
    jsr_sdp_max_states: int = 32       # largest reduced block the SDP is run on
    jsr_sdp_time_s: float = 60.0       # the SDP bisection's time budget per cell
    delay_s: tuple[float, ...] = ()    # constant sensor delays in seconds instead of delay_steps (any real >= 0)
    gain_scale: float | None = None    # adaptation gain x factor (alpha of paper-gain, gamma of the default)
    end_of_run: bool = True            # adaptive laws: also linearise at the end of a run of the cell's scenario
    region: bool = False               # certified cells: a region of attraction (sampled level of V = e'Pe)
    region_rigorous: bool = False      # and its rigorous bound where the map is the plant and the law alone
    mean_square: bool | None = None    # every cell: ms_spectral_radius under the scenario's link distribution
    #                                    (None: when the link is random, mean_square.random_link)
    manoeuvre: bool | None = None      # cells mean-square stable (else rho < 1): the frozen-time growth along
    #                                    the nominal run of the reference motion (ltv.manoeuvre_growth;
    #                                    None: when the reference moves and the mean square is on)

    def __post_init__(self) -> None:
        from workbench.base.errors import SpecError
        from workbench.control.variants import CONTROLLER_VARIANTS
        check_grid(self.h, self.delay_steps, self.delay_s)
        for c in self.controllers:
            if c not in CONTROLLER_VARIANTS:
                raise SpecError("controller", f"unknown controller {c!r} (valid: {', '.join(CONTROLLER_VARIANTS)})")
        if self.jsr_length is not None and not (0 <= int(self.jsr_length) <= 8):
            raise SpecError("jsr_length", f"must be in 0..8 (0: no jitter bounds), got {self.jsr_length}")
        if self.jsr_sdp not in ("auto", "always", "off"):
            raise SpecError("jsr_sdp", f"must be auto, always or off, got {self.jsr_sdp!r}")
        if not 1 <= int(self.jsr_sdp_max_states) <= 200:
            raise SpecError("jsr_sdp_max_states", f"must be in 1..200, got {self.jsr_sdp_max_states}")
        if not float(self.jsr_sdp_time_s) > 0:
            raise SpecError("jsr_sdp_time_s", f"must be > 0, got {self.jsr_sdp_time_s}")
        if self.gain_scale is not None and not float(self.gain_scale) > 0:
            raise SpecError("gain_scale", f"must be > 0, got {self.gain_scale}")

    @property
    def n_delays(self) -> int:
        return len(self.delay_s or self.delay_steps)

    def delays(self, h: float) -> list:
        """The cells' delays at ``h`` in periods: the step counts, or T / h (real) for delay_s."""
        if not self.delay_s:
            return [int(d) for d in self.delay_steps]
        from workbench.spec.specs import seconds_to_steps
        return [k + f for k, f in (seconds_to_steps(T, h) for T in self.delay_s)]

    def to_dict(self) -> dict[str, Any]:
        extra = {"delay_s": [float(T) for T in self.delay_s]} if self.delay_s else {}
        return {**extra, "h": [float(v) for v in self.h], "delay_steps": [int(d) for d in self.delay_steps],
                "controllers": list(self.controllers), "certify": bool(self.certify), "jsr_length": self.jsr_length,
                "jsr_sdp": self.jsr_sdp, "jsr_sdp_max_states": int(self.jsr_sdp_max_states),
                "jsr_sdp_time_s": float(self.jsr_sdp_time_s),
                "gain_scale": self.gain_scale, "end_of_run": bool(self.end_of_run),
                **({"manoeuvre": bool(self.manoeuvre)} if self.manoeuvre is not None else {}),
                "region": bool(self.region), "region_rigorous": bool(self.region_rigorous),
                **({"mean_square": bool(self.mean_square)} if self.mean_square is not None else {})}


def grid_scenario(base: Scenario, plan: StabilityPlan, h: float, d: int) -> Scenario:
    """The base scenario at one grid point, as the sweep builds it (same D_max), no noise.
    With ``plan.delay_s``: the sensor delay max(delay_s) in seconds (the fractional closed loop,
    D_max = 2 k + d_a + 2 for its k whole periods at h), no jitter; every delay of the plan at h is
    then data of the one Function (``d`` is not used)."""
    from workbench.studies.sweep import SweepPlan, scenario_for
    if plan.delay_s:
        from workbench.spec.specs import DelaySpec, seconds_to_steps
        k = max(seconds_to_steps(T, h)[0] for T in plan.delay_s)
        sc = scenario_for(base, SweepPlan(h=tuple(plan.h), delay_steps=(k,), seeds=1), float(h), k, 0.0,
                          base.controller.m_lower, 0, base.noise.seed)
        dl = {key: v for key, v in sc.delay.to_dict().items() if key not in ("sensor_steps", "sensor_s", "resolved_h")}
        if dl.get("actuator_s") is not None:
            dl.pop("actuator_steps", None)
        dl.update(sensor_s=float(max(plan.delay_s)), pattern="none", amplitude=0,
                  max_steps=2 * k + sc.delay.actuator_steps + 2)
        sc = sc.replace(delay=DelaySpec(**dl))
        if plan.gain_scale is not None:
            from workbench.studies.sweep import scale_gain
            sc = scale_gain(sc, float(plan.gain_scale))
        return sc
    sp = SweepPlan(h=tuple(plan.h), delay_steps=tuple(plan.delay_steps), seeds=1)
    amp = min(base.delay.amplitude, int(d))
    sc = scenario_for(base, sp, float(h), int(d), 0.0, base.controller.m_lower, amp, base.noise.seed)
    if plan.gain_scale is not None:
        from workbench.studies.sweep import scale_gain
        sc = scale_gain(sc, float(plan.gain_scale))
    return sc


def boundaries(cells: list[dict[str, Any]], key: str = "stable") -> dict[str, dict[str, Any]]:
    """Per controller: d*(h), the largest d with every d' <= d stable, and h*(d), the largest h
    with every h' <= h stable (None: the smallest value is already unstable)."""
    out: dict[str, dict[str, Any]] = {}
    for ctrl in dict.fromkeys(c["controller"] for c in cells):
        mine = [c for c in cells if c["controller"] == ctrl]
        hs = sorted({c["h"] for c in mine})
        ds = sorted({c["d"] for c in mine})
        flag = {(c["h"], c["d"]): bool(c[key]) for c in mine}
        out[ctrl] = {"d_star": {f"{h:g}": stable_prefix({d: flag[(h, d)] for d in ds if (h, d) in flag}) for h in hs},
                     "h_star": {str(d): stable_prefix({h: flag[(h, d)] for h in hs if (h, d) in flag}) for d in ds}}
    return out


@record("stability", schema=1)
@dataclass(frozen=True)
class StabilityStudy(Record):
    """What ``uuvwb stability`` found, saved as ``DIR/stability.json``.

    plan: :meth:`StabilityPlan.to_dict`; cells: one row per (controller, h, d) (see
    :func:`analyse_cell`: spectral_radius / stable of the root-free linearisation at its
    operating_point, certified / certificate (a proof of local exponential stability there, with
    its method), spectral_radius_U_frozen / _U_states, dominant mode, fixed point, sector, jsr,
    ms_spectral_radius / mean_square_stable; adaptive laws: operating_points, spectral_radius_loop,
    leakage; compared with a sweep: measured_rho, seeds, stable_share);
    boundaries: {controller: {"d_star": {h: d*}, "h_star": {d: h*}}} (:func:`boundaries`);
    h_max_conditions: h_max of (55)-(57) for the scenario's design; timing: seconds;
    mean_square_agreement: the mean-square radius against the share of stable seeds per cell;
    settling_agreement: the same rules for ms_settles (predicted to settle: mean-square stable and
    the error-visible radius brings the error the manoeuvre leaves within the tolerance before
    the acceptance window)."""

    ROWS: ClassVar[dict[str, dict[str, Any]]] = {
        "cells": {"controller": "str", "h": "num", "d": "num", "spectral_radius": "num?", "stable": "bool?"}}

    scenario: str
    plan: dict[str, Any]
    cells: tuple[dict[str, Any], ...]
    boundaries: dict[str, Any]
    h_max_conditions: float | None
    timing: dict[str, Any] = field(default_factory=dict)
    agreement: tuple[dict[str, Any], ...] = ()      # :func:`agreement` per controller, when compared
    sweep: str | None = None                        # the sweep folder it was compared with
    mean_square_agreement: dict[str, Any] | None = None   # :func:`.comparison.mean_square_agreement`
    settling_agreement: dict[str, Any] | None = None      # :func:`.comparison.settling_agreement`

    @property
    def controllers(self) -> list[str]:
        return list(dict.fromkeys(c["controller"] for c in self.cells))

    def with_agreement(self, sweep: Any, where: str | None = None, scenario: Any = None) -> "StabilityStudy":
        """This study with its agreement against ``sweep`` (a SweepSummary, cells or case records):
        per controller (:func:`agreement`), and the cells with the sweep's ``seeds`` and
        ``stable_share`` and the mean-square radius scored against them
        (:func:`.comparison.mean_square_agreement`); given the ``scenario`` the sweep ran, also
        the cells' ``ms_time_constant_s`` / ``ms_settling_time_s`` / ``ms_settles`` and their
        score (:func:`.comparison.settling_agreement`)."""
        import dataclasses
        keys = ["stable"] + (["stable_switched"] if any(c.get("jsr") for c in self.cells) else [])
        rows = tuple(agreement(self, sweep, c, key=k) for k in keys for c in self.controllers)
        cells = with_seed_shares(list(self.cells), sweep)
        settle = None
        if scenario is not None:
            budget = settling_budget(scenario)
            cells = with_settling(cells, budget)
            settle = settling_agreement(cells, budget)
        return dataclasses.replace(self, agreement=rows, sweep=where, cells=tuple(cells),
                                   mean_square_agreement=mean_square_agreement(cells), settling_agreement=settle)

    def with_measured(self, measured: dict[tuple[str, float, int], dict[str, Any]]) -> "StabilityStudy":
        """The cells with the rho measured on the simulated run of the same (controller, h, d)
        (:func:`workbench.studies.stability.measured.measure_records`): ``measured_rho`` beside
        ``spectral_radius`` (None where no run was measured), ``measured_rho_U_frozen`` beside
        ``spectral_radius_U_frozen``, and the measurement's window and spread under ``measured``."""
        import dataclasses
        cells = []
        for c in self.cells:
            m = measured.get((c["controller"], round(float(c["h"]), 12), int(c["d"])))
            cells.append(dict(c, measured_rho=None if m is None else m["measured_rho"],
                              measured_rho_U_frozen=None if m is None else m.get("measured_rho_U_frozen"),
                              measured=m))
        return dataclasses.replace(self, cells=tuple(cells))

    def with_miss_explanations(self, base: Scenario, *, every: int = 10, limit: int = 6) -> "StabilityStudy":
        """The agreement rows with an LTV profile (:func:`ltv_profile`) of each cell the
        linearisation calls stable and the simulation does not (at most ``limit`` per row): the
        base scenario at that cell with its own manoeuvre, jitter, noise and first seed."""
        import dataclasses
        from workbench.studies.sweep import SweepPlan, scenario_for
        plan = StabilityPlan(**{k: v for k, v in self.plan.items() if k in ("h", "delay_steps", "controllers")})
        sp = SweepPlan(h=tuple(plan.h), delay_steps=tuple(plan.delay_steps), seeds=1)
        rows = []
        for a in self.agreement:
            a = dict(a, misses=[dict(m) for m in a["misses"]])
            todo = [m for m in a["misses"] if m["predicted"] == "stable" and m["simulated"] == "unstable"][:limit]
            for m in todo:
                sc = scenario_for(base, sp, m["h"], m["d"], float(np.max(base.noise.std)), base.controller.m_lower,
                                  min(base.delay.amplitude, m["d"]), base.noise.seed)
                r = ltv_profile(sc, a["controller"], every=every)
                m["ltv"] = {k: r[k] for k in ("max_rho_manoeuvre", "max_rho_after", "fraction_rho_above_1",
                                              "diverged_at_s")}
            rows.append(a)
        return dataclasses.replace(self, agreement=tuple(rows))

    def cell(self, controller: str, h: float, d: int) -> dict[str, Any]:
        for c in self.cells:
            if c["controller"] == controller and abs(c["h"] - h) < 1e-12 and c["d"] == d:
                return c
        raise KeyError((controller, h, d))


def _analyse_group(args: tuple) -> tuple[list[dict[str, Any]], float]:
    """One (controller, h): build its LoopJacobian and analyse every d of the plan (a pool task)."""
    base, plan, ctrl, h, jsr_length = args
    full = apply_controller_variant(grid_scenario(base, plan, h, max(plan.delay_steps, default=0)), ctrl)
    sc = analysis_design(grid_scenario(base, plan, h, max(plan.delay_steps, default=0)), ctrl)
    lj = LoopJacobian.build(sc)
    lj.root_sign = full.controller.root_sign if has_root(full.controller) else "none"
    labels = state_labels(lj.layout)
    cells = []
    adapts = sc.controller.adaptation != "off"
    for i, d in enumerate(plan.delays(h)):
        run_sc = None
        if adapts and plan.end_of_run and not plan.delay_s:    # the cell's scenario on the study's own Function
            run_sc = analysis_design(cell_run_scenario(base, plan.h, plan.delay_steps, h, int(d), plan.gain_scale),
                                     ctrl)
        cell = analyse_cell(lj, d, ctrl, labels, certify=plan.certify, jsr_length=jsr_length,
                            jsr_sdp=plan.jsr_sdp, jsr_sdp_max_states=plan.jsr_sdp_max_states,
                            jsr_sdp_time_s=plan.jsr_sdp_time_s, run_scenario=run_sc, region=plan.region,
                            region_rigorous=plan.region_rigorous,
                            link=(base.delay, base.noise) if mean_square_on(base, plan) else None)
        cell.pop("_fp", None)
        if manoeuvre_on(base, plan):
            cell["manoeuvre"] = cell_manoeuvre(lj, base, plan, ctrl, h, int(d), cell)
            cell["wall_time_s"] += (cell["manoeuvre"] or {}).get("wall_time_s", 0.0)
        if plan.delay_s:
            cell["delay_s"] = float(plan.delay_s[i])
            cell["T_d"] = float(plan.delay_s[i])
        cells.append(cell)
    return cells, lj.build_time_s


def manoeuvre_on(base: Scenario, plan: StabilityPlan) -> bool:
    """Whether the cells get ``manoeuvre`` (:func:`cell_manoeuvre`): as the plan says, by default
    (None) when the scenario's reference moves and the cells get a mean-square radius (the
    settling prediction reads it); never with delays in seconds."""
    if plan.delay_s:
        return False
    return (bool(base.reference.moves and mean_square_on(base, plan)) if plan.manoeuvre is None
            else bool(plan.manoeuvre))


def cell_manoeuvre(lj: LoopJacobian, base: Scenario, plan: StabilityPlan, ctrl: str, h: float, d: int,
                   cell: dict[str, Any]) -> dict[str, Any] | None:
    """The frozen-time growth along the nominal run of the cell (:func:`.ltv.manoeuvre_growth` on
    :func:`.ltv.nominal_run_scenario` of the cell's run, on the study's own Function; U frozen for
    a law that adapts) with ``wall_time_s``; only where it can change a prediction: a cell that is
    mean-square stable (without a mean-square radius: rho < 1).  None elsewhere or when the
    reference does not move."""
    r = cell.get("ms_spectral_radius")
    if not ((r is not None and r < 1.0) or (r is None and cell["stable"])):
        return None
    t0 = time.perf_counter()
    run = analysis_design(cell_run_scenario(base, plan.h, plan.delay_steps, h, d, plan.gain_scale), ctrl)
    mg = manoeuvre_growth(lj, nominal_run_scenario(run), hold_U=bool(cell["adapts"]))
    if mg is None:
        return None
    mg["wall_time_s"] = time.perf_counter() - t0
    return mg


def mean_square_on(base: Scenario, plan: StabilityPlan) -> bool:
    """Whether the cells get ``ms_spectral_radius``: as the plan says, by default (None) when the
    scenario's link is random (:func:`.mean_square.random_link`); never with delays in seconds."""
    if plan.delay_s:
        return False
    return bool(random_link(base.delay, base.noise) if plan.mean_square is None else plan.mean_square)


def run_stability(base: Scenario, plan: StabilityPlan, *,
                  progress: Callable[[int, int], None] | None = None, jobs: int = 1) -> StabilityStudy:
    """Every cell of ``plan``: one LoopJacobian per (controller, h), every d as data.

    ``jobs`` > 1: the (controller, h) groups run on that many worker processes (each builds its own
    Functions; the cells come back in the plan's order, the same numbers as with jobs = 1)."""
    from workbench.studies.conditions import scenario_conditions
    t_start = time.perf_counter()
    cells: list[dict[str, Any]] = []
    total = len(plan.controllers) * len(plan.h) * plan.n_delays
    builds = []
    done = 0
    jitter = base.delay.pattern != "none" and base.delay.amplitude > 0
    jsr_length = (4 if jitter else 0) if plan.jsr_length is None else int(plan.jsr_length)
    if progress:
        progress(0, total)
    groups = [(base, plan, ctrl, h, jsr_length) for ctrl in plan.controllers for h in plan.h]
    jobs = max(1, min(int(jobs), len(groups)))

    def collect(results):
        nonlocal done
        for group_cells, build_s in results:
            cells.extend(group_cells)
            builds.append(build_s)
            done += len(group_cells)
            if progress:
                progress(done, total)
    if jobs == 1:
        collect(map(_analyse_group, groups))
    else:
        from workbench.studies.sweep import ProcessBackend
        with ProcessBackend(jobs) as backend:
            collect(backend.pool.imap(_analyse_group, groups, chunksize=1))
    cond = scenario_conditions(base)
    times = [c["wall_time_s"] for c in cells]
    return StabilityStudy(
        scenario=base.name, plan={**plan.to_dict(), "mean_square": mean_square_on(base, plan),
                                     "manoeuvre": manoeuvre_on(base, plan)}, cells=tuple(cells), boundaries=boundaries(cells),
        h_max_conditions=cond.h_max,
        timing={"total_s": time.perf_counter() - t_start, "jacobian_builds_s": builds,
                "per_cell_s_median": float(np.median(times)) if times else None,
                "per_cell_s_max": float(np.max(times)) if times else None},
        provenance=Provenance.capture(scenario=base.to_dict(), seeds=()))
