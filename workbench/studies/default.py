"""The default studies of ``uuvwb report``: run each one and save its record into one folder.

:func:`run_default_studies` is the only place where the report's numbers are computed; the
report stage then renders that folder exactly as it renders any folder given to
``uuvwb report --from`` (:func:`workbench.report.build.render_report`).  Each study is saved
as soon as it finishes, under a fixed name:

=================  ===================  =====================================================
name               record kind          study
=================  ===================  =====================================================
scenario           scenario             the scenario as run (dict and TOML)
model-card         model-card           :func:`workbench.studies.model_card.scenario_model_card`
conditions         conditions           :func:`workbench.studies.conditions.scenario_conditions`
case-study         case-study           :func:`workbench.studies.case_study.case_study`
bounds             bounds               :func:`workbench.studies.bounds.bounds_record`
verification       verification         :func:`workbench.studies.verification.verification_study`
residual           residual             :func:`workbench.studies.residual.residual_record`
sweep              sweep-summary        :func:`workbench.studies.sweep.sweep_summary` (cases in sweep/cases)
stability          stability            :func:`workbench.studies.stability.run_stability` on the map's h, d and
                                        controllers, with its agreement with the map's cells
margins            stability-margins    :func:`margins_record`: delay, jitter and loss margins (fixed U = 0, three h)
influence          influence            :func:`workbench.studies.influence.influence_study` (cases in influence/cases)
robust-map         robust-map           only when asked (``robust``): :func:`workbench.studies.robust.run_robust_study`
                                        on the map's h, d and first controller (cases in robust-sweep/cases)
=================  ===================  =====================================================
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

from workbench.spec.specs import Scenario

# The report-sized stability map: 5 h x 6 d cells, 2 seeds, the default controller against the
# non-adaptive U = 0 baseline (120 runs of 50 s).  50 s, not the scenario's 60 s, but past the end
# of the manoeuvre (30 s) by 20 s, so that a cell's class (rms over the last 20 s) scores how the
# loop settles after the move, which is what the linearised stability study predicts, and not the
# tracking during it.  It runs on the CasADi VM: measured on this 2-core machine, 36 s CPU for
# 120 runs of 30 s, against 92 s for generated C from an empty cache (ten libraries, one per
# controller and h, to compile).  ``full`` is the README's standard grid
# (generated C when a compiler works: there the compiles pay off).
REPORT_MAP = dict(h=(0.05, 0.1, 0.15, 0.2, 0.3), delay_steps=(0, 1, 2, 4, 6, 8), seeds=2,
                  controllers=("default", "fixed-zero"), duration_s=50.0)
FULL_MAP = dict(h=(0.02, 0.05, 0.1, 0.2), delay_steps=(0, 1, 2, 3, 5, 8), seeds=3,
                m_lower=("M", 0.8, "M_RB"), noise_std=(0.0, 1e-2))


def stability_record(sc: Scenario, plan, summary, *, full: bool = False,
                     step: Callable[[str], None] | None = None, records: list[dict[str, Any]] | None = None):
    """The linearised stability study on the map's own h, d and controllers, scored against the
    map's cells (:meth:`workbench.studies.stability.StabilityStudy.with_agreement`).

    The report-sized study leaves out the jitter bounds (the map is scored on the constant-delay
    verdict ``stable``, and the SDP upper bound can take up to a minute a cell) and runs the (controller, h)
    groups on two processes; the sector certificate stays on (the default and fixed-U laws have
    no root term, so it costs nothing there).  The adaptive law is linearised at its leakage fixed
    point only (the end-of-run operating points cost one run and one fixed point a cell: 237 s
    against 158 s for the map's 60 cells, measured on this loaded 2-core machine).  ``full`` keeps
    the study's own defaults.  ``records``: the map's case records; each cell then gets the rho
    measured on its simulated run (:func:`workbench.studies.stability.measured.measure_records`,
    replayed on the engine that ran it)."""
    import os

    from workbench.studies.stability import StabilityPlan, run_stability
    step = step or (lambda s: None)
    # no manoeuvre growth: it feeds the settling prediction only, which the map is not scored on here
    # (its 50 s runs leave no time between the end of the motion and the acceptance window)
    splan = StabilityPlan(h=tuple(plan.h), delay_steps=tuple(plan.delay_steps), controllers=tuple(plan.controllers),
                          jsr_length=None if full else 0, end_of_run=full, manoeuvre=False)
    jobs = min(2, os.cpu_count() or 1)
    study = run_stability(sc, splan, jobs=jobs,
                          progress=lambda k, n: step(f"stability study {k}/{n} cells") if k == n and n else None)
    if records:
        from workbench.studies.stability.measured import measure_records
        cells = [(c["controller"], c["h"], c["d"]) for c in study.cells]
        study = study.with_measured(measure_records(
            records, cells=cells, jobs=jobs, progress=lambda k, n: step(f"measured rho {k}/{n} cells") if k == n and n else None))
    return study.with_agreement(summary, "sweep")


MARGIN_H = (0.1, 0.2, 0.3)    # the report's margins: fixed U = 0 at these h


def margins_record(sc: Scenario | dict[str, Any], *, full: bool = False):
    """The margins (:func:`workbench.studies.stability.margins.run_margins`): per h the delay margin
    T_d*(h), and at the scenario's nominal delay the jitter and loss margins.  Report-sized: fixed
    U = 0 at MARGIN_H (43 s wall, 26 s CPU on this 2-core machine with the mean-square radius on
    the exact block reduction); ``full``: both of the report map's controllers at the full map's h
    from 0.05 s (the adaptive law's cells beyond the mean-square state limit get the delay margin only)."""
    from workbench.studies.stability.margins import run_margins
    sc = sc if isinstance(sc, Scenario) else Scenario.from_dict(sc)
    # the full map's h from 0.05 s: at 0.02 s a delay of 1 s is 50 periods of history, a Jacobian of
    # thousands of states a fixed point
    hs = tuple(h for h in FULL_MAP["h"] if h >= 0.05) if full else MARGIN_H
    ctrls = REPORT_MAP["controllers"] if full else ("fixed-zero",)
    return run_margins(sc, h=hs, controllers=ctrls, delay_steps=(int(sc.delay.sensor_steps),), link=True)


def run_default_studies(sc: Scenario, data: str | Path, *, full: bool = False,
                        step: Callable[[str], None] | None = None,
                        robust: dict[str, int] | None = None) -> list[str]:
    """Run every default study on ``sc`` and save its record into ``data``; the names saved.

    ``robust``: {"samples": N, "rank_samples": M, "vehicle_seed": S} adds the robust map over N
    vehicles drawn from the vehicle's ``[uncertainty]`` table (simulated on the map's grid, seeds and
    duration, and predicted), with the ranking of the drawn parameters on M more; None: not run.

    numpy's BLAS runs on one thread here: the studies' matrices are small (at most ~1.5k) and the
    sweep and the stability study already keep both cores busy with worker processes; OpenBLAS's
    own threads on top made an eigenvalue problem of 200 states ~4x slower on this machine."""
    with _one_blas_thread():
        return _run_default_studies(sc, data, full=full, step=step, robust=robust)


def _one_blas_thread():
    from threadpoolctl import threadpool_limits   # a core dependency
    return threadpool_limits(1, user_api="blas")


def _run_default_studies(sc: Scenario, data: str | Path, *, full: bool = False,
                         step: Callable[[str], None] | None = None,
                         robust: dict[str, int] | None = None) -> list[str]:
    from workbench.control.variants import CASE_STUDY_VARIANTS, CONTROLLER_VARIANTS, apply_controller_variant
    from workbench.spec.scenario import scenario_record
    from workbench.studies.bounds import bounds_record
    from workbench.studies.case_study import case_study
    from workbench.studies.conditions import scenario_conditions
    from workbench.studies.influence import influence_study
    from workbench.studies.model_card import scenario_model_card
    from workbench.studies.residual import residual_record
    from workbench.studies.sweep import SweepPlan, run_sweep, sweep_summary
    from workbench.studies.verification import verification_study

    data = Path(data)
    data.mkdir(parents=True, exist_ok=True)
    step = step or (lambda s: None)
    saved: list[str] = []

    def save(rec, name: str) -> None:
        rec.save(data, name)
        saved.append(name)
        step(name)

    from workbench.studies.sweep import ProcessBackend
    # the verification study (symbolic derivations and checks, one process, the longest serial
    # study) runs on a worker process beside the others and is saved when it is done
    with ProcessBackend(1) as bg:
        pending: list[tuple[str, Any]] = [("verification", bg.pool.apply_async(
            verification_study, (), dict(points=48 if full else 16, codegen_points=8 if full else 3)))]
        # the margins at a few h: queued behind it on the same worker
        pending.append(("margins", bg.pool.apply_async(margins_record, (sc.to_dict(),), dict(full=full))))

        def collect(wait: bool = False) -> None:
            while pending and (wait or pending[0][1].ready()):
                name, job = pending.pop(0)
                save(job.get(), name)

        save(scenario_record(sc), "scenario")
        save(scenario_model_card(sc), "model-card")
        save(scenario_conditions(sc), "conditions")
        cs = case_study(sc, CASE_STUDY_VARIANTS, progress=step)
        save(cs, "case-study")
        kw = dict(h_values=(0.05, 0.1, 0.2), delay_steps=(0, 2, 5), noise_std=(0.0, 1e-3, 1e-2))
        if not full:
            kw.update(delay_steps=(0, 3), noise_std=(0.0, 1e-2), duration_s=30.0)
        save(bounds_record(sc, **kw), "bounds")
        collect()
        if "fixed-ustar" in cs.runs:
            save(residual_record(cs.runs["fixed-ustar"], apply_controller_variant(sc, "fixed-ustar")), "residual")
        plan = SweepPlan(controllers=tuple(CONTROLLER_VARIANTS), **FULL_MAP) if full else SweepPlan(**REPORT_MAP)
        run = run_sweep(sc, plan, data / "sweep", engine="auto" if full else "vm",
                        progress=lambda k, n: step(f"stability map {k}/{n}") if k == n else None)
        summary = sweep_summary(sc, plan, run.records,
                                run_info={"computed_now": run.computed, "skipped": run.skipped})
        save(summary, "sweep")
        collect()
        save(stability_record(sc, plan, summary, full=full, step=step, records=run.records), "stability")
        collect()
        if robust:
            from workbench.studies.robust import run_robust_study
            save(run_robust_study(sc, data, h=tuple(plan.h), delay_steps=tuple(plan.delay_steps),
                                  controller=plan.controllers[0], samples=int(robust["samples"]),
                                  rank_samples=int(robust.get("rank_samples", 0)),
                                  vehicle_seed=int(robust.get("vehicle_seed", 0)), seeds=int(plan.seeds),
                                  duration_s=plan.duration_s, step=step), "robust-map")
            collect()
        base = sc if full else sc.replace(duration_s=30.0)
        save(influence_study(base, data / "influence", seeds=2 if full else 1), "influence")
        collect(wait=True)
    return saved
