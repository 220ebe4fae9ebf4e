"""Margins a link designer can use: how much more delay, jitter and loss a cell takes.

Three margins, each the largest value of one link parameter for which the linearised loop at its
fixed point stays stable, found the same way (:func:`first_crossing`): the parameter is scanned
on a coarse grid from the value that is known to be stable, the first grid point where the
figure reaches 1 brackets the crossing, and bisection narrows that bracket to the stated
resolution.  Nothing guarantees that the figure grows monotonically with the parameter (a
delay can destabilise a loop and a longer one stabilise it again); the margin is therefore the
first crossing along the scan, the scan's later points are kept, and a stable point above the
crossing is reported (``stable_again_at``).  Between two coarse points below the crossing a
narrow unstable interval would go unseen: the scan's spacing is part of the result.

* **Delay margin** T_d* [s] (:func:`delay_margin`): the largest constant sensor delay in seconds
  with rho < 1, rho the spectral radius of the linearisation at the hold fixed point with the
  delay as data of one closed-loop Function per h (the fractional-delay loop of docs/delays.md:
  T = (k + f) h, the fraction f an input, so the bisection runs over the continuous delay and
  not over whole periods).  The bracket is grown by doubling the top of the scan (one Function
  per top) until rho >= 1 is found or the cap is reached (then T_d* >= the cap).
* **Jitter margin** (:func:`jitter_margin`): the largest spread of the delay around the nominal
  d0 for which the loop stays mean-square stable (:func:`.mean_square.ms_spectral_radius` < 1).
  For a uniform link the spread is a real amplitude a in periods (:func:`spread_distribution`:
  the continuous uniform jitter on +-(a + 1/2) periods rounded to whole periods, which is the
  integer uniform on +-a at whole a); for a pmf link it is the factor s on the probability of
  every off-nominal value (s = 1 the scenario's pmf, :func:`scaled_pmf`).
* **Loss margin** (:func:`loss_margin`): the largest Bernoulli loss probability q (the scenario's
  delay distribution kept), or for a Gilbert-Elliott link the largest factor on its two loss
  probabilities.

A radius is that of the cell's linearisation: small-signal, at the fixed point, and (for the
mean-square margins) about second moments averaged over the link's randomness; see
docs/delays.md for what that does and does not imply.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar

import numpy as np

from workbench.base.records import Provenance, Record, record

LIMIT = 1.0                # a radius >= 1 is unstable
DELAY_TOL_S = 0.005        # default resolution of the delay margin [s]
SPREAD_TOL = 0.02          # default resolution of the jitter margin (periods, or the pmf factor)
LOSS_TOL = 0.005           # default resolution of the loss margin (probability, or the factor)
MAX_BISECTIONS = 60


def first_crossing(f: Callable[[float], float], grid, *, tol: float, limit: float = LIMIT,
                   known: dict[float, float] | None = None) -> dict[str, Any]:
    """The first crossing of ``f(x) >= limit`` along the increasing ``grid``, bisected to ``tol``.

    Every grid point is evaluated (``known`` holds values already computed, by x), then the
    interval between the last stable point before the first unstable one and that point is
    halved until it is at most ``tol`` wide.  ``margin`` is the stable end of that bracket (None
    when the first grid point is already unstable), ``crossed`` False when no grid point is
    unstable (then ``margin`` is the last grid point, a lower bound).  ``stable_again_at``: grid
    points above the crossing where ``f`` is below ``limit`` again (the figure is not monotone
    there)."""
    xs = [float(x) for x in grid]
    if not xs or any(b <= a for a, b in zip(xs, xs[1:])):
        raise ValueError("grid must be non-empty and strictly increasing")
    if not tol > 0:
        raise ValueError("tol must be > 0")
    vals = dict(known or {})

    def ev(x: float) -> float:
        if x not in vals:
            vals[x] = float(f(x))
        return vals[x]
    scan = [(x, ev(x)) for x in xs]
    bad = [i for i, (_, v) in enumerate(scan) if not v < limit]     # NaN counts as unstable
    out: dict[str, Any] = {"scan": [list(p) for p in scan], "resolution": float(tol), "bisection": []}
    if not bad:
        out.update(margin=xs[-1], bracket=[xs[-1], None], crossed=False, stable_again_at=[])
    elif bad[0] == 0:
        out.update(margin=None, bracket=[None, xs[0]], crossed=True,
                   stable_again_at=[x for x, v in scan[1:] if v < limit])
    else:
        j = bad[0]
        lo, hi = xs[j - 1], xs[j]
        for _ in range(MAX_BISECTIONS):
            if hi - lo <= tol:
                break
            mid = 0.5 * (lo + hi)
            v = ev(mid)
            out["bisection"].append([mid, v])
            if v < limit:
                lo = mid
            else:
                hi = mid
        out.update(margin=lo, bracket=[lo, hi], crossed=True,
                   stable_again_at=[x for x, v in scan[j + 1:] if v < limit])
    out["evaluations"] = len(out["scan"]) + len(out["bisection"])
    out["values"] = vals
    return out


# ------------------------------------------------------------------ link families
def spread_distribution(a: float) -> dict[int, float]:
    """{delta_d: P} of the uniform jitter of real amplitude ``a`` >= 0 periods: the continuous
    uniform on [-(a + 1/2), a + 1/2] rounded to whole periods, i.e. 1 / (2a + 1) on every |k| <= floor(a)
    and (a - floor(a)) / (2a + 1) on +-(floor(a) + 1).  At a whole ``a`` it is the integer uniform
    on +-a (the scenario's ``pattern = "uniform"``)."""
    a = float(a)
    if not (a >= 0 and math.isfinite(a)):
        raise ValueError(f"amplitude must be a finite number >= 0, got {a}")
    k = int(math.floor(a + 1e-12))
    frac = max(a - k, 0.0)
    out = {j: 1.0 / (2 * a + 1) for j in range(-k, k + 1)}
    if frac > 1e-12:
        out[-(k + 1)] = out[k + 1] = frac / (2 * a + 1)
    return out


def scaled_pmf(values, probabilities, s: float) -> dict[int, float]:
    """{delta_d: P} of the pmf with the probability of every value other than 0 times ``s`` (the
    rest on delta_d = 0); s = 1 is the pmf itself, s = 0 the constant nominal delay.  Valid for
    0 <= s <= 1 / P(delta_d != 0)."""
    pmf: dict[int, float] = {}
    for v, p in zip(values, probabilities):
        pmf[int(v)] = pmf.get(int(v), 0.0) + float(p)
    off = sum(p for v, p in pmf.items() if v != 0)
    if s < 0 or (off > 0 and s * off > 1.0 + 1e-12):
        raise ValueError(f"factor must be in [0, {1.0 / off if off else math.inf:g}], got {s}")
    out = {v: s * p for v, p in pmf.items() if v != 0}
    out[0] = max(0.0, 1.0 - s * off)
    return out


def pmf_delay(delay, dist: dict[int, float]):
    """The DelaySpec ``delay`` with its jitter replaced by the pmf ``dist`` (values with P > 0)."""
    vals = sorted(v for v, p in dist.items() if p > 0)
    probs = [dist[v] for v in vals]
    total = sum(probs)
    return delay.replace(pattern="pmf", values=vals, probabilities=[p / total for p in probs], amplitude=0)


def spread_family(delay, d0: int) -> dict[str, Any]:
    """How the jitter margin spreads the delay of ``delay`` at the nominal d0: ``kind`` "amplitude"
    (uniform, or no jitter: the real amplitude a in periods, up to d0) or "pmf factor" (the
    factor s on the pmf's off-nominal probabilities, up to 1 / P(delta_d != 0) and to what keeps
    every delay >= 0), its ``top``, the scenario's own value ``nominal`` and ``delay_of(x)``."""
    if delay.pattern == "pmf":
        pmf = scaled_pmf(delay.values, delay.probabilities, 1.0)
        off = sum(p for v, p in pmf.items() if v != 0)
        top = 1.0 / off if off > 0 else 0.0
        return {"kind": "pmf factor", "top": top, "nominal": 1.0,
                "delay_of": lambda s: pmf_delay(delay, scaled_pmf(delay.values, delay.probabilities, s))}
    nominal = float(min(int(delay.amplitude), int(d0))) if delay.pattern == "uniform" else 0.0
    return {"kind": "amplitude", "top": float(d0), "nominal": nominal,
            "delay_of": lambda a: pmf_delay(delay, spread_distribution(a))}


def loss_family(noise) -> dict[str, Any]:
    """How the loss margin scales the link's losses: ``kind`` "probability" (Bernoulli: q itself,
    in [0, 1)) or "loss factor" (Gilbert-Elliott: both loss probabilities times s, up to
    1 / max(loss_good, loss_bad)), its ``top``, the scenario's ``nominal`` and ``noise_of(x)``."""
    if noise.loss_model == "gilbert-elliott":
        lmax = max(noise.loss_good, noise.loss_bad)
        top = 1.0 / lmax if lmax > 0 else 0.0
        return {"kind": "loss factor", "top": top, "nominal": 1.0,
                "noise_of": lambda s: noise.replace(loss_good=min(1.0, s * noise.loss_good),
                                                    loss_bad=min(1.0, s * noise.loss_bad))}
    return {"kind": "probability", "top": 0.9, "nominal": float(noise.drop_probability),
            "noise_of": lambda q: noise.replace(drop_probability=float(q))}


def coarse_grid(top: float, points: int, *, start: float = 0.0) -> list[float]:
    """``points`` + 1 evenly spaced values from ``start`` to ``top`` (both included)."""
    return [float(v) for v in np.linspace(start, top, int(points) + 1)]


# ------------------------------------------------------------------ the loop's margins
def cell_scenario(base, controller: str, h: float, T_top: float):
    """The analysed scenario of one (controller, h) with the sensor delay ``T_top`` seconds (the
    fractional closed loop whose D_max covers every delay up to it), as the stability study's
    ``--delay-s`` cells are built."""
    from workbench.studies.stability.linearisation import analysis_design
    from workbench.studies.stability.study import StabilityPlan, grid_scenario
    plan = StabilityPlan(h=(float(h),), delay_s=(float(T_top),), controllers=(controller,))
    return analysis_design(grid_scenario(base, plan, float(h), 0), controller)


def loop_rho(lj, d: float, labels: list | None = None) -> float:
    """rho of the linearisation at the hold fixed point with the constant delay d periods (real),
    U as states when the controller adapts (the stability study's ``spectral_radius``)."""
    from workbench.studies.stability.linearisation import fixed_point, spectrum, state_labels
    fp = fixed_point(lj, d)
    labels = state_labels(lj.layout) if labels is None else labels
    return float(spectrum(fp.A, fp.core, fp.decoupled, labels)["spectral_radius"])


def delay_margin(base, controller: str, h: float, *, top_s: float = 1.0, cap_s: float = 4.0, points: int = 8,
                 tol_s: float = DELAY_TOL_S, progress: Callable[[], None] | None = None) -> dict[str, Any]:
    """T_d*(h): the largest constant sensor delay in seconds with rho < 1 (see the module).

    The scan is ``points`` intervals over [0, top_s]; while no point is unstable the top doubles
    (a new Function for the longer history) up to ``cap_s``.  The result: ``T_d_star`` [s],
    ``bracket`` [s], ``resolution_s``, ``crossed`` (False: T_d* >= ``T_d_star`` = the cap),
    ``scan`` [[T, rho]], ``bisection``, ``stable_again_at``, ``rho_at_zero``, ``evaluations``,
    ``functions`` (the tops built) and ``wall_time_s``."""
    from workbench.studies.stability.linearisation import LoopJacobian, state_labels
    t0 = time.perf_counter()
    known: dict[float, float] = {}
    top = min(float(top_s), float(cap_s))
    tops = []
    while True:
        lj = LoopJacobian.build(cell_scenario(base, controller, h, top))
        tops.append(top)
        labels = state_labels(lj.layout)

        def f(T, lj=lj, labels=labels):
            if progress:
                progress()
            return loop_rho(lj, T / h, labels)
        grid = coarse_grid(top, points * len(tops))
        res = first_crossing(f, grid, tol=tol_s, known=known)
        known = res.pop("values")
        if res["crossed"] or top >= cap_s:
            break
        top = min(2 * top, float(cap_s))
    return {"controller": controller, "h": float(h), "T_d_star": res["margin"], "bracket": res["bracket"],
            "resolution_s": float(tol_s), "crossed": res["crossed"], "scan": res["scan"],
            "bisection": res["bisection"], "stable_again_at": res["stable_again_at"],
            "rho_at_zero": known.get(0.0), "evaluations": res["evaluations"], "functions": tops,
            "cap_s": float(cap_s), "wall_time_s": time.perf_counter() - t0}


def _ms_margin(radius: Callable[[float], dict | None], family: dict[str, Any], *, points: int, tol: float,
               at_zero: float | None, progress: Callable[[], None] | None) -> dict[str, Any]:
    """first_crossing of the mean-square radius over the family's parameter on [0, top]."""
    info: dict[float, dict] = {}

    def f(x):
        if progress:
            progress()
        r = radius(x)
        info[x] = r
        return math.nan if r is None else r["ms_spectral_radius"]
    known = {} if at_zero is None else {0.0: float(at_zero)}
    grid = coarse_grid(family["top"], points)
    nominal = float(family["nominal"])
    if 0.0 < nominal < family["top"] and min(abs(nominal - x) for x in grid) > 1e-12:
        grid = sorted(grid + [nominal])      # the scenario's own link is a scan point: its radius is reported
    res = first_crossing(f, grid, tol=tol, known=known)
    vals = res.pop("values")
    m = res["margin"]
    return {"kind": family["kind"], "nominal": family["nominal"], "top": family["top"], "margin": m,
            "bracket": res["bracket"], "resolution": float(tol), "crossed": res["crossed"],
            "scan": res["scan"], "bisection": res["bisection"], "stable_again_at": res["stable_again_at"],
            "evaluations": res["evaluations"], "ms_spectral_radius_at_nominal": vals.get(nominal),
            "nominal_stable": (None if m is None and res["crossed"] else
                               bool(m is not None and family["nominal"] <= m)),
            "modes_at_margin": None if m not in info or info[m] is None else info[m]["modes"]}


def delay_fault_rate(delay, noise, d0: int, max_age: int) -> float:
    """The per-step probability that the held sample ages past the loop's horizon (a delay fault,
    where the mean-square chain is cut) in the chain's quasi-stationary regime: 1 - the Perron
    root of the (sub-stochastic) mode transition matrix."""
    from workbench.studies.stability.mean_square import delay_distribution, link_chain, mode_chain
    dist = delay_distribution(delay, d0)
    if dist is None:
        return math.nan
    losses, link_P = link_chain(noise)
    _, P = mode_chain(dist, losses, link_P, max_age)
    return float(max(0.0, 1.0 - np.max(np.abs(np.linalg.eigvals(P)))))


def worst_case_amplitude(lj, fp, d0: int, length: int = 4, *, cache: dict | None = None) -> dict[str, Any]:
    """The other side of the jitter margin: per whole amplitude a = 1 .. d0 the necessary bound of
    the joint spectral radius over every admissible pattern of +-a (:func:`.jitter.jsr_bounds`,
    closed walks up to ``length``, no SDP).  ``destabilising_amplitude``: the smallest a whose
    bound is >= 1 (some pattern of +-a destabilises the linearisation, whatever its probability);
    the worst-case margin is below it (the bound is necessary only, so it can be lower still)."""
    from workbench.studies.stability.jitter import jsr_bounds, switched_modes
    rows, first = [], None
    for a in range(1, int(d0) + 1):
        mats, _ = switched_modes(lj, fp, int(d0), a, cache=cache)
        lower = float(jsr_bounds(mats, int(d0), a, length, sdp="off")["lower"])
        rows.append([a, lower])
        if lower >= 1.0:
            first = a
            break
    return {"jsr_lower": rows, "destabilising_amplitude": first, "length": int(length)}


FAULT_RATE = 1e-3   # the largest per-step delay-fault rate at which a mean-square radius is read as the loop's


def fault_limit(rate: Callable[[float], float], top: float, tol: float) -> dict[str, Any]:
    """The largest parameter in [0, top] whose delay-fault rate (``rate``: per step, cheap, from the
    mode chain alone) stays at most FAULT_RATE, by the same scan and bisection (64 intervals):
    ``top`` (that parameter, or the family's top), ``limited`` (the rate reached FAULT_RATE)."""
    res = first_crossing(lambda x: rate(x) / FAULT_RATE, coarse_grid(top, 64), tol=tol / 4, limit=1.0 + 1e-12)
    m = res["margin"]
    return {"top": float(top if m is None and not res["crossed"] else (m or 0.0)), "limited": bool(res["crossed"]),
            "fault_rate_limit": FAULT_RATE}


def cell_link_margins(lj, fp, d0: int, delay, noise, *, points: int = 6, spread_tol: float = SPREAD_TOL,
                      loss_tol: float = LOSS_TOL, rho: float | None = None,
                      progress: Callable[[], None] | None = None) -> dict[str, Any]:
    """The jitter and loss margins of one cell (``lj`` and its fixed point ``fp`` at the nominal
    delay d0 in whole periods) under the scenario's link (``delay``, ``noise``): each by
    :func:`first_crossing` of :func:`.mean_square.ms_spectral_radius` over ``points`` coarse
    intervals of its family (:func:`spread_family`, :func:`loss_family`), up to where the delay-fault
    rate reaches FAULT_RATE (:func:`fault_limit`; ``limited_by`` says which ended the margin).  The
    jitter margin keeps the scenario's losses, the loss margin the scenario's delay distribution.  ``rho``: the cell's
    constant-delay rho (the mean-square radius with neither jitter nor losses is rho^2, so that
    point costs nothing)."""
    from workbench.studies.stability.mean_square import ms_spectral_radius
    t0 = time.perf_counter()
    max_age = int(lj.layout.Ls) - int(lj.loop.scenario.delay.actuator_steps)
    sf, lf = spread_family(delay, d0), loss_family(noise)
    lossless = float(noise.loss_rate) == 0.0
    constant = delay.pattern not in ("uniform", "pmf") or (delay.pattern == "uniform" and delay.amplitude == 0)
    r2 = None if rho is None else float(rho) ** 2
    families = {"jitter": (sf, lambda x: sf["delay_of"](x), lambda x: noise, spread_tol, r2 if lossless else None),
                "loss": (lf, lambda x: delay, lambda x: lf["noise_of"](x), loss_tol, r2 if constant else None)}
    out: dict[str, Any] = {}
    cache: dict = {}          # the cell's mode Jacobians, evaluated once for every radius and the worst case
    for key, (fam, delay_of, noise_of, tol, at_zero) in families.items():
        # where the loop's horizon cuts more than FAULT_RATE of the runs a step, the mean-square
        # radius (of the runs that do not fault) no longer speaks for the loop: the scan stops there
        lim = fault_limit(lambda x: delay_fault_rate(delay_of(x), noise_of(x), d0, max_age), fam["top"], tol)
        fam = dict(fam, top=lim["top"])
        m = _ms_margin(lambda x: ms_spectral_radius(lj, fp, d0, delay_of(x), noise_of(x), cache=cache), fam,
                       points=points,
                       tol=tol, at_zero=at_zero, progress=progress)
        m["fault_limit"] = lim
        m["limited_by"] = (None if m["margin"] is None else "mean square" if m["crossed"] else
                           "delay fault rate" if lim["limited"] else "top of the family")
        x = m["margin"]
        m["delay_fault_rate_at_margin"] = None if x is None else delay_fault_rate(delay_of(x), noise_of(x), d0, max_age)
        out[key] = m
    jitter, loss = out["jitter"], out["loss"]
    h = float(lj.loop.scenario.controller.h)
    if jitter["kind"] == "amplitude" and jitter["margin"] is not None:
        jitter["margin_s"] = jitter["margin"] * h
    jitter["worst_case"] = worst_case_amplitude(lj, fp, d0, cache=cache) if jitter["kind"] == "amplitude" else None
    at = [m["ms_spectral_radius_at_nominal"] for m in (jitter, loss) if m["ms_spectral_radius_at_nominal"] is not None]
    return {"d": int(d0), "T_d": d0 * h, "ms_spectral_radius": at[0] if at else None, "jitter": jitter, "loss": loss,
            "max_age": max_age,
            "wall_time_s": time.perf_counter() - t0}


# ------------------------------------------------------------------ the study
MS_STATES = 2000    # default: the mean-square margins only where the reduced loop has at most this many states
                    # (the case study's adaptive law: 906, 8-34 s a cell on the exact block reduction)


def link_summary(delay, noise, d0: int) -> dict[str, Any]:
    """The scenario's link as the margins read it: the delay distribution at d0 and the losses."""
    from workbench.studies.stability.mean_square import delay_distribution
    dist = delay_distribution(delay, d0) or {}
    out = {"pattern": delay.pattern, "d0": int(d0), "amplitude": int(delay.amplitude),
           "delays": {str(k): float(v) for k, v in sorted(dist.items())},
           "loss_model": noise.loss_model, "loss_rate": float(noise.loss_rate),
           "drop_probability": float(noise.drop_probability)}
    if noise.loss_model == "gilbert-elliott":
        out.update(loss_good=float(noise.loss_good), loss_bad=float(noise.loss_bad),
                   p_good_bad=float(noise.p_good_bad), p_bad_good=float(noise.p_bad_good))
    return out


def check_margin_options(*, h, controllers, delay_steps, cap_s, points, tol_s, ms_states,
                         spread_tol: float = SPREAD_TOL, loss_tol: float = LOSS_TOL) -> None:
    """Field-named errors for the margins' options (before any work)."""
    from workbench.base.errors import SpecError
    from workbench.control.variants import CONTROLLER_VARIANTS
    from workbench.spec.specs import check_grid
    check_grid(tuple(h), tuple(delay_steps), ())
    for c in controllers:
        if c not in CONTROLLER_VARIANTS:
            raise SpecError("controller", f"unknown controller {c!r} (valid: {', '.join(CONTROLLER_VARIANTS)})")
    if not (0 < float(cap_s) <= 60):
        raise SpecError("margin_max_delay_s", f"must be in (0, 60] s, got {cap_s}")
    if not (2 <= int(points) <= 100):
        raise SpecError("margin_points", f"must be in 2..100, got {points}")
    if not (1e-6 <= float(tol_s) <= 1.0):
        raise SpecError("margin_tol_s", f"must be in [1e-6, 1] s, got {tol_s}")
    for name, v in (("margin_spread_tol", spread_tol), ("margin_loss_tol", loss_tol)):
        if not (1e-6 <= float(v) <= 0.5):
            raise SpecError(name, f"must be in [1e-6, 0.5], got {v}")
    if not (1 <= int(ms_states) <= 5000):
        raise SpecError("margin_ms_states", f"must be in 1..5000, got {ms_states}")


def run_margins(base, *, h, controllers, delay_steps, cap_s: float = 4.0, points: int = 6,
                tol_s: float = DELAY_TOL_S, link: bool = True, ms_states: int = MS_STATES,
                spread_tol: float = SPREAD_TOL, loss_tol: float = LOSS_TOL,
                progress: Callable[[int, int], None] | None = None) -> "StabilityMargins":
    """Per (controller, h) the delay margin (:func:`delay_margin`) and, with ``link``, per
    (controller, h, d) of ``delay_steps`` the jitter and loss margins (:func:`cell_link_margins`),
    where the cell's reduced loop has at most ``ms_states`` states (the mean-square radius costs
    about the square of it).  ``progress(k, n)`` counts the fixed points and mean-square radii
    evaluated against an estimate of their number (the coarse scans and the bisections)."""
    from workbench.studies.stability.jitter import mode_core_states
    from workbench.studies.stability.linearisation import (LoopJacobian, analysis_design, fixed_point, spectrum,
                                                           state_labels)
    from workbench.studies.stability.study import StabilityPlan, grid_scenario
    check_margin_options(h=h, controllers=controllers, delay_steps=delay_steps, cap_s=cap_s, points=points,
                         tol_s=tol_s, ms_states=ms_states, spread_tol=spread_tol, loss_tol=loss_tol)
    t0 = time.perf_counter()

    def bisections(width: float, tol: float) -> int:
        return max(0, math.ceil(math.log2(max(width / tol, 1.0))))
    per_delay = {hv: points + 3 + bisections(max(1.0, 4 * float(hv)) / (points + 2), tol_s) for hv in h}
    per_cell = 2 * (points + 1) + bisections(1.0 / points, spread_tol) + bisections(0.9 / points, loss_tol)
    # progress counts fixed points and mean-square radii, against an estimate (scan + bisection)
    total = len(controllers) * sum(per_delay[hv] + (per_cell * len(delay_steps) if link else 0) for hv in h)
    done, expected = 0, 0

    def tick(n: int = 1) -> None:
        nonlocal done, total
        done += n
        total = max(total, done + 1)
        if progress:
            progress(done, total)

    def finish(group: int) -> None:             # a group done: the count moves to its expected end
        nonlocal expected
        expected += group
        if done < expected:
            tick(expected - done)
    if progress:
        progress(0, total)
    delays, cells = [], []
    plan = StabilityPlan(h=tuple(h), delay_steps=tuple(delay_steps), controllers=tuple(controllers))
    for ctrl in controllers:
        for hv in h:
            top = max(1.0, 4 * float(hv))
            delays.append(delay_margin(base, ctrl, float(hv), top_s=min(top, cap_s), cap_s=cap_s,
                                       points=max(2, int(points) + 2), tol_s=tol_s, progress=tick))
            finish(per_delay[hv])
            if not link:
                continue
            lj = LoopJacobian.build(analysis_design(grid_scenario(base, plan, float(hv), max(delay_steps)), ctrl))
            labels = state_labels(lj.layout)
            for d0 in delay_steps:
                fp = fixed_point(lj, int(d0))
                rho = float(spectrum(fp.A, fp.core, fp.decoupled, labels)["spectral_radius"])
                states = int(mode_core_states({0: fp.A}, fp.free).size)
                row = {"controller": ctrl, "h": float(hv), "d": int(d0), "T_d": int(d0) * float(hv),
                       "spectral_radius": rho, "reduced_states": states}
                if states > ms_states:
                    row.update(jitter=None, loss=None,
                               reason=f"not attempted: {states} reduced states > {ms_states} (--margin-ms-states)")
                else:
                    # the link at this cell: the scenario's jitter and losses about d0 (not about the
                    # scenario's own nominal delay, which a spread of d0 periods would take below zero)
                    cell_delay = grid_scenario(base, plan, float(hv), int(d0)).delay
                    row.update(cell_link_margins(lj, fp, int(d0), cell_delay, base.noise, points=points, rho=rho,
                                                spread_tol=spread_tol, loss_tol=loss_tol, progress=tick))
                    row["reason"] = None
                cells.append(row)
                finish(per_cell)
    total = done
    if progress:
        progress(done, total)
    d_ref = int(base.delay.sensor_steps)
    return StabilityMargins(
        scenario=base.name, link=link_summary(base.delay, base.noise, d_ref),
        plan={"h": [float(v) for v in h], "controllers": list(controllers),
              "delay_steps": [int(d) for d in delay_steps], "max_delay_s": float(cap_s), "points": int(points),
              "resolution_s": float(tol_s), "spread_resolution": float(spread_tol), "loss_resolution": float(loss_tol),
              "link": bool(link), "ms_states": int(ms_states)},
        delay=tuple(delays), cells=tuple(cells), timing={"total_s": time.perf_counter() - t0},
        provenance=Provenance.capture(scenario=base.to_dict(), seeds=()))


@record("stability-margins", schema=1)
@dataclass(frozen=True)
class StabilityMargins(Record):
    """What ``uuvwb stability --margins`` found, saved as ``DIR/margins.json``.

    link: :func:`link_summary` of the scenario; plan: the grid and resolutions; delay: one row per
    (controller, h) (:func:`delay_margin`: T_d_star [s], bracket, scan [[T, rho]]); cells: one row
    per (controller, h, d) with ``jitter`` and ``loss`` (:func:`cell_link_margins`, null where not
    attempted, ``reason`` says why); timing: seconds."""

    ROWS: ClassVar[dict[str, dict[str, Any]]] = {
        "delay": {"controller": "str", "h": "num", "T_d_star": "num?", "crossed": "bool"},
        "cells": {"controller": "str", "h": "num", "d": "num", "spectral_radius": "num?"}}

    scenario: str
    link: dict[str, Any]
    plan: dict[str, Any]
    delay: tuple[dict[str, Any], ...]
    cells: tuple[dict[str, Any], ...] = ()
    timing: dict[str, Any] = field(default_factory=dict)
