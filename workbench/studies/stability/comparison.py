"""Agreement of the prediction with the simulated maps: recall, false alarms and the boundary
d*(h) per controller against a sweep's classes, and the mean-square radius against the share of
stable seeds per cell."""

from __future__ import annotations

from typing import Any

import numpy as np

from workbench.studies.stability.linearisation import stable_prefix

MS_STABLE_SHARE = 0.95     # a cell predicted mean-square stable needs at least this share of stable seeds

# ------------------------------------------------------------------ agreement with simulation
def _sim_cells(sweep: Any) -> list[dict[str, Any]]:
    """Sweep cells from a SweepSummary, a list of cells or a list of case records."""
    from workbench.studies.sweep import summarise
    cells = getattr(sweep, "cells", sweep)
    cells = list(cells)
    if cells and "metrics" in cells[0]:
        cells = summarise(cells)
    return cells


def agreement(study: Any, sweep: Any, controller: str, *, key: str = "stable") -> dict[str, Any]:
    """How the prediction ``key`` of ``study`` (a StabilityStudy or its cells) matches the sweep's
    cells for one controller.  A cell is simulated-stable when the sweep's class is ``stable``.

    recall: predicted-unstable among the simulated-unstable cells (None when none is unstable);
    false_alarm_rate: predicted-unstable among the simulated-stable cells;
    boundary: d*(h) predicted and simulated per h, their distance in grid steps of d."""
    pcells = [c for c in getattr(study, "cells", study) if c["controller"] == controller]
    scells = [c for c in _sim_cells(sweep) if c["controller"] == controller]
    sim, rms = {}, {}
    for c in scells:                      # worst over conditions of the same (h, d)
        k = (round(float(c["h"]), 12), int(c["d"]))
        sim[k] = sim.get(k, True) and c["class"] == "stable"
        rms[k] = c.get("rms_pos_err_last20_m_max")
    pred = {(round(float(c["h"]), 12), int(c["d"])): c for c in pcells}
    common = sorted(set(sim) & set(pred))
    unstable = [k for k in common if not sim[k]]
    stable = [k for k in common if sim[k]]
    def flag(c):
        if key in c:
            return bool(c[key])
        if key == "stable_switched":      # results saved before the field existed
            return bool(c["stable"] and not (c.get("jsr") and c["jsr"]["lower"] >= 1.0))
        raise KeyError(key)
    hits = [k for k in unstable if not flag(pred[k])]
    alarms = [k for k in stable if not flag(pred[k])]
    ds = sorted({k[1] for k in common})
    hs = sorted({k[0] for k in common})

    def dstar(flags, h):
        return stable_prefix({d: flags[(h, d)] for d in ds if (h, d) in flags})

    def idx(v):
        return -1 if v is None else ds.index(v)
    pflag = {k: flag(pred[k]) for k in common}
    bnd = []
    for h in hs:
        p, s_ = dstar(pflag, h), dstar({k: sim[k] for k in common}, h)
        bnd.append({"h": h, "d_star_predicted": p, "d_star_simulated": s_, "grid_steps": abs(idx(p) - idx(s_))})
    misses = [{"h": k[0], "d": k[1], "simulated": "stable" if sim[k] else "unstable",
               "predicted": "stable" if pflag[k] else "unstable", "spectral_radius": pred[k]["spectral_radius"],
               "measured_rho": pred[k].get("measured_rho"),
               "jsr_lower": (pred[k].get("jsr") or {}).get("lower"), "simulated_rms_last20_m": rms.get(k)}
              for k in common if pflag[k] != sim[k]]
    return {"controller": controller, "key": key, "cells": len(common), "simulated_unstable": len(unstable),
            "recall": len(hits) / len(unstable) if unstable else None,
            "false_alarms": len(alarms), "false_alarm_rate": len(alarms) / len(stable) if stable else None,
            "boundary": bnd, "boundary_within_one_step": all(b["grid_steps"] <= 1 for b in bnd),
            "boundary_max_steps": max((b["grid_steps"] for b in bnd), default=0), "misses": misses,
            "measured": measured_agreement([pred[k] for k in common])}


def measured_agreement(cells: list[dict[str, Any]]) -> dict[str, Any] | None:
    """How close the measured rho is to the predicted one over ``cells`` (prediction cells with
    ``measured_rho``): the median and largest |measured_rho - spectral_radius|, the same with U
    frozen where the law adapts (against the prediction at the leakage fixed point and, where the
    cell has it, at the end-of-run operating point: the U the measured run holds), and the cells on
    different sides of 1.  None when none is measured."""
    import numpy as np
    have = [c for c in cells if c.get("measured_rho") is not None]
    if not have:
        return None
    diff = [abs(c["measured_rho"] - c["spectral_radius"]) for c in have]
    fro = [abs(c["measured_rho_U_frozen"] - c["spectral_radius_U_frozen"]) for c in have
           if c.get("measured_rho_U_frozen") is not None and c.get("spectral_radius_U_frozen") is not None]
    # the same loop at the operating point the run reached (U held at its end-of-run value), where
    # the study linearised there too
    eor = []
    for c in have:
        op = next((o for o in c.get("operating_points") or () if o.get("operating_point") == "end of run, U frozen"),
                  None)
        if op and op.get("spectral_radius") is not None and c.get("measured_rho_U_frozen") is not None:
            eor.append(abs(c["measured_rho_U_frozen"] - op["spectral_radius"]))
    sides = [{"h": c["h"], "d": c["d"], "spectral_radius": c["spectral_radius"], "measured_rho": c["measured_rho"]}
             for c in have if (c["measured_rho"] < 1.0) != (c["spectral_radius"] < 1.0)]
    return {"cells": len(have), "median_abs_difference": float(np.median(diff)),
            "max_abs_difference": float(np.max(diff)),
            "median_abs_difference_U_frozen": float(np.median(fro)) if fro else None,
            "median_abs_difference_U_frozen_end_of_run": float(np.median(eor)) if eor else None,
            "other_side_of_1": sides}


def _cell_key(c: dict[str, Any]) -> tuple[str, float, float]:
    return (c["controller"], round(float(c["h"]), 12), round(float(c["d"]), 12))


def seed_shares(sweep: Any) -> dict[tuple[str, float, float], dict[str, int]]:
    """Per (controller, h, d) of the sweep: its seeds and how many of them are ``stable``; where the
    sweep has other conditions of that cell (noise, M_lower, ...), the worst one (the lowest share),
    as :func:`agreement` takes the worst class."""
    out: dict[tuple[str, float, float], dict[str, int]] = {}
    for c in _sim_cells(sweep):
        n, ok = c.get("seeds"), c.get("n_stable")
        if not n or ok is None:
            continue
        k, row = _cell_key(c), {"seeds": int(n), "n_stable": int(ok)}
        if k not in out or row["n_stable"] / row["seeds"] < out[k]["n_stable"] / out[k]["seeds"]:
            out[k] = row
    return out


def with_seed_shares(cells: list[dict[str, Any]], sweep: Any) -> list[dict[str, Any]]:
    """``cells`` with ``seeds`` and ``stable_share`` (the share of the cell's seeds whose class is
    ``stable``) from the sweep; None where the sweep has no such cell."""
    shares = seed_shares(sweep)
    out = []
    for c in cells:
        s = shares.get(_cell_key(c))
        out.append(dict(c, seeds=None if s is None else s["seeds"],
                        stable_share=None if not s or not s["seeds"] else s["n_stable"] / s["seeds"]))
    return out


def mean_square_agreement(cells: list[dict[str, Any]], *, min_share: float = MS_STABLE_SHARE) -> dict[str, Any] | None:
    """The mean-square prediction against the seeds, over the cells with both ``ms_spectral_radius``
    and ``stable_share`` (:func:`with_seed_shares`).  Two rules: every cell predicted mean-square
    stable has at least ``min_share`` of its seeds stable; every cell none of whose seeds is stable
    is predicted mean-square unstable.  ``holds`` iff both do; ``breaks`` lists the cells that break
    either (``rule``: "predicted stable, share below" or "all seeds fail, predicted stable"), and
    ``per_controller`` the same counts per controller.  None when no cell has both figures."""
    return _seed_rules(cells, lambda c: c["ms_spectral_radius"] < 1.0, min_share=min_share)


def _seed_rules(cells: list[dict[str, Any]], predicted, *, min_share: float) -> dict[str, Any] | None:
    """The two rules of :func:`mean_square_agreement` for the prediction ``predicted(cell) -> bool``
    over the cells with ``ms_spectral_radius`` and ``stable_share``; the counts also give
    ``false_alarms``: cells predicted not to be stable whose share is at least ``min_share``."""
    have = [c for c in cells if c.get("ms_spectral_radius") is not None and c.get("stable_share") is not None]
    if not have:
        return None

    def block(rows):
        pred = [c for c in rows if predicted(c)]
        fail = [c for c in rows if c["stable_share"] == 0.0]
        shares = [c["stable_share"] for c in pred]
        return {"cells": len(rows), "seeds_min": min(int(c["seeds"]) for c in rows),
                "predicted_stable_cells": len(pred),
                "predicted_stable_min_share": min(shares) if shares else None,
                "predicted_stable_below_share": sum(1 for v in shares if v < min_share),
                "all_fail_cells": len(fail),
                "all_fail_predicted_unstable": sum(1 for c in fail if not predicted(c)),
                "false_alarms": sum(1 for c in rows if not predicted(c) and c["stable_share"] >= min_share),
                "holds": bool(all(v >= min_share for v in shares) and not any(predicted(c) for c in fail))}
    breaks = []
    for c in have:
        if not predicted(c) or c["stable_share"] >= min_share:
            continue
        # (a cell whose seeds all fail and is predicted stable breaks both rules)
        rule = "all seeds fail, predicted stable" if c["stable_share"] == 0.0 else "predicted stable, share below"
        breaks.append({"controller": c["controller"], "h": c["h"], "d": c["d"], "rule": rule,
                       "ms_spectral_radius": c["ms_spectral_radius"], "spectral_radius": c.get("spectral_radius"),
                       "ms_settling_time_s": c.get("ms_settling_time_s"),
                       "manoeuvre_log_growth": c.get("manoeuvre_log_growth"),
                       "stable_share": c["stable_share"], "seeds": c.get("seeds")})
    ctrls = list(dict.fromkeys(c["controller"] for c in have))
    alarms = [{"controller": c["controller"], "h": c["h"], "d": c["d"], "ms_spectral_radius": c["ms_spectral_radius"],
               "ms_settling_time_s": c.get("ms_settling_time_s"), "stable_share": c["stable_share"]}
              for c in have if not predicted(c) and c["stable_share"] >= min_share]
    return {**block(have), "min_share": float(min_share), "false_alarm_cells": alarms,
            "cells_without_ms": sum(1 for c in cells if c.get("ms_spectral_radius") is None
                                    and c.get("stable_share") is not None),
            "breaks": breaks, "per_controller": {k: block([c for c in have if c["controller"] == k]) for k in ctrls}}


# ------------------------------------------------------------------ settling within the run
def ms_time_constant(ms_radius: float, h: float) -> float:
    """The rms time constant [s] of a loop whose second moment contracts by ``ms_radius`` a sample
    of ``h`` seconds: E|x_k|^2 ~ rho_ms^k, so the rms ~ rho_ms^(k/2) = exp(-k h / tau) with
    tau = 2 h / (-ln rho_ms); inf when rho_ms >= 1 (no contraction)."""
    if not ms_radius < 1.0:
        return float("inf")
    if ms_radius <= 0.0:
        return 0.0
    return 2.0 * float(h) / -float(np.log(ms_radius))


def ms_settling_time(tau: float, e0_over_tol: float) -> float:
    """Time [s] for an rms error of e0 to shrink to the tolerance at time constant ``tau``:
    tau ln(e0 / tol); 0 when e0 is already within the tolerance."""
    if e0_over_tol <= 1.0:
        return 0.0
    return float(tau) * float(np.log(e0_over_tol))


def settling_budget(scenario: Any) -> dict[str, Any]:
    """What the run leaves a loop to settle in, read from the scenario.

    e0_over_tol: the error the loop is started with, eta(0) - eta_r(0), over the acceptance
    tolerance, the worse of position (|.|_1:3 / position_tol_m) and attitude (|.|_4:6 /
    attitude_tol_rad) -- the one offset the scenario puts on the loop by construction (the
    reference itself moves smoothly; what the manoeuvre leaves behind is not known to a linear
    prediction, and is assumed no larger);
    available_s: from the end of the reference motion (t_end of a moving reference, else 0) to the
    start of the acceptance window (duration - window_s, 0 when the window is the whole run), at
    least 0."""
    ref, acc = scenario.reference, scenario.acceptance
    err = np.asarray(scenario.eta0, float) - np.asarray(ref.start, float)
    pos, att = float(np.linalg.norm(err[:3])), float(np.linalg.norm(err[3:6]))
    t_ref = float(ref.t_end) if ref.moves else 0.0
    t_win = max(0.0, float(scenario.duration_s) - float(acc.window_s))
    return {"e0_position_m": pos, "e0_attitude_rad": att,
            "e0_over_tol": max(pos / float(acc.position_tol_m), att / float(acc.attitude_tol_rad)),
            "reference_end_s": t_ref, "window_start_s": t_win, "available_s": max(0.0, t_win - t_ref)}


def settling_radius(cell: dict[str, Any], *, error_visible: bool = True) -> tuple[float | None, str]:
    """(radius, what it is of) that the settling time of ``cell`` is read from: for a law that
    adapts, ``ms_spectral_radius_U_frozen`` (the loop with U held at its operating point: the
    acceptance scores the position and attitude error, and the slowest modes of U, the leakage
    1 - sigma a sample, move U, not the error); else, or with ``error_visible`` False, or where
    the cell has no U-frozen radius (a record saved before it existed), ``ms_spectral_radius``,
    the whole state."""
    fro = cell.get("ms_spectral_radius_U_frozen")
    if error_visible and cell.get("adapts") and fro is not None:
        return float(fro), "U frozen"
    r = cell.get("ms_spectral_radius")
    return (None if r is None else float(r)), "whole state"


def manoeuvre_log_growth(cell: dict[str, Any]) -> float | None:
    """max(0, ln G) of the cell's frozen-time growth along the nominal manoeuvre (``manoeuvre``,
    :func:`.ltv.manoeuvre_growth`): how much larger than the initial error the error the motion
    leaves is taken to be (at least as large: no credit for contraction during the motion); inf
    when the nominal run faulted during it; None where the cell has none."""
    m = cell.get("manoeuvre")
    if not m:
        return None
    if m.get("diverged_at_s") is not None:
        return float("inf")
    return max(0.0, float(m["log_growth"]))


def with_settling(cells: list[dict[str, Any]], budget: dict[str, Any], *,
                  error_visible: bool = True, manoeuvre: bool = True) -> list[dict[str, Any]]:
    """``cells`` with ``ms_time_constant_s`` (:func:`ms_time_constant` of the radius of
    :func:`settling_radius`, named in ``ms_settling_radius_of``), ``ms_settling_time_s`` and
    ``ms_settles``: mean-square stable (the whole state's ``ms_spectral_radius`` < 1) and the error
    settled within ``budget["available_s"]`` (:func:`settling_budget`); None where the cell has no
    mean-square radius.  The settling time is :func:`ms_settling_time` from ``e_start_over_tol``:
    ``budget["e0_over_tol"]`` times, with ``manoeuvre`` and where the cell has it, the growth the
    frozen-time linearisation gives along the nominal manoeuvre (:func:`manoeuvre_log_growth`,
    ``manoeuvre_log_growth`` in the row)."""
    out = []
    for c in cells:
        r = c.get("ms_spectral_radius")
        rs, of = settling_radius(c, error_visible=error_visible)
        if r is None or rs is None:
            out.append(dict(c, ms_time_constant_s=None, ms_settling_time_s=None, ms_settles=None,
                            ms_settling_radius_of=None, manoeuvre_log_growth=None, e_start_over_tol=None))
            continue
        lg = manoeuvre_log_growth(c) if manoeuvre else None
        e_start = (float("inf") if lg == float("inf") else
                   float(budget["e0_over_tol"]) * float(np.exp(min(lg or 0.0, 700.0))))
        tau = ms_time_constant(rs, c["h"])
        ts = ms_settling_time(tau, e_start)
        out.append(dict(c, ms_time_constant_s=tau, ms_settling_time_s=ts, ms_settling_radius_of=of,
                        manoeuvre_log_growth=lg, e_start_over_tol=e_start,
                        ms_settles=bool(r < 1.0 and ts <= budget["available_s"])))
    return out


def settling_agreement(cells: list[dict[str, Any]], budget: dict[str, Any], *,
                       min_share: float = MS_STABLE_SHARE, error_visible: bool = True,
                       manoeuvre: bool = True) -> dict[str, Any] | None:
    """The two rules of :func:`mean_square_agreement` with ``ms_settles`` as the prediction
    (:func:`with_settling` on ``cells`` at ``budget``), and ``budget`` itself.  None when no cell
    has both a mean-square radius and a share of stable seeds."""
    rows = with_settling(cells, budget, error_visible=error_visible, manoeuvre=manoeuvre)
    a = _seed_rules(rows, lambda c: bool(c["ms_settles"]), min_share=min_share)
    if a is None:
        return None
    return {**a, "budget": dict(budget), "error_visible": bool(error_visible),
            "manoeuvre": bool(manoeuvre and any(c.get("manoeuvre_log_growth") is not None for c in rows))}
