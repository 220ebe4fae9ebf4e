"""The report's link section, rendered from saved records alone: the scenario's link, the
mean-square map beside the stable share, the margin curves and tables."""

from __future__ import annotations

from types import SimpleNamespace

import pytest


def _margins_record():
    from workbench.studies.stability.margins import StabilityMargins
    scan = [[0.0, 0.9], [0.5, 0.95], [1.0, 1.02]]
    delay = tuple({"controller": "fixed-zero", "h": h, "T_d_star": t, "bracket": [t, t + 0.004], "crossed": True,
                   "resolution_s": 0.005, "scan": scan, "bisection": [], "stable_again_at": [], "evaluations": 3}
                  for h, t in ((0.1, 0.91), (0.3, 0.70)))
    jit = {"kind": "amplitude", "nominal": 1.0, "top": 3.0, "margin": 2.4, "bracket": [2.4, 2.45], "crossed": True,
           "resolution": 0.05, "scan": [], "bisection": [], "stable_again_at": [], "evaluations": 5,
           "worst_case": {"jsr_lower": [[1, 0.97], [2, 1.03]], "destabilising_amplitude": 2, "length": 4}}
    loss = dict(jit, kind="probability", nominal=0.0, top=0.9, margin=0.31, bracket=[0.31, 0.32])
    cells = ({"controller": "fixed-zero", "h": 0.1, "d": 3, "spectral_radius": 0.944, "jitter": jit, "loss": loss,
              "reason": None, "ms_spectral_radius": 0.89},)
    return StabilityMargins(scenario="paper-case-study", link={"d0": 3}, delay=delay, cells=cells,
                            plan={"points": 6, "max_delay_s": 4.0, "resolution_s": 0.005, "spread_resolution": 0.05,
                                  "loss_resolution": 0.01, "link": True})


def test_link_section_from_records(tmp_path):
    from workbench.report.margins import render_link
    from workbench.report.sections import RenderContext
    from workbench.spec.scenario import load_scenario, scenario_record
    (tmp_path / "figures").mkdir()
    sc = load_scenario("paper-case-study")            # sensor delay 3 +- 1 uniform, no losses
    study = SimpleNamespace(cells=[{"controller": "fixed-zero", "h": 0.1, "d": 3, "ms_spectral_radius": 0.89}])
    sweep = SimpleNamespace(cells=[{"controller": "fixed-zero", "h": 0.1, "d": 3, "seeds": 2, "n_stable": 1}])
    recs = {"scenario": [scenario_record(sc)], "stability": [study], "sweep-summary": [sweep],
            "stability-margins": [_margins_record()]}
    [sec] = render_link(recs, RenderContext(root=tmp_path, sources=[tmp_path]))
    tables = [b for b in sec.blocks if hasattr(b, "rows")]
    # the distribution of the uniform +-1 jitter around 3 periods: 1/3 on each of 2, 3, 4
    dist = tables[0].rows
    assert [r[0] for r in dist] == ["2", "3", "4"] and all(float(r[2]) == pytest.approx(1 / 3, abs=1e-4) for r in dist)
    text = " ".join(getattr(b, "text", "") for b in sec.blocks)
    assert "2 seed(s) a cell" in text and "--seeds 20" in text       # few seeds: said, with the command
    assert "no losses" in text
    margin_rows = tables[1].rows
    assert margin_rows[0][:3] == ["fixed-zero", "0.1", "0.91"]
    link_row = tables[2].rows[0]
    assert link_row[4] == "0.89" and link_row[6] == "±2 (JSR ≥ 1.03)"     # the worst case beside the ms margin
    for name in ("link_distribution.png", "mean_square_map.png", "margins.png"):
        assert (tmp_path / "figures" / name).stat().st_size > 10_000, name


def test_link_section_without_margins_names_the_command(tmp_path):
    from workbench.report.margins import MARGINS_COMMAND, render_link
    from workbench.report.sections import RenderContext
    from workbench.spec.scenario import load_scenario, scenario_record
    (tmp_path / "figures").mkdir()
    [sec] = render_link({"scenario": [scenario_record(load_scenario("paper-case-study"))]},
                        RenderContext(root=tmp_path, sources=[tmp_path]))
    text = " ".join(getattr(b, "text", "") for b in sec.blocks)
    assert MARGINS_COMMAND in text and "--mean-square --compare-sweep S --out P" in text


def test_margins_of_several_runs_are_combined():
    import dataclasses

    from workbench.report.margins import combined_margins
    a = _margins_record()
    b = dataclasses.replace(a, delay=(dict(a.delay[0], h=0.2, T_d_star=0.83), dict(a.delay[1], T_d_star=0.69)),
                            cells=())
    m = combined_margins([a, b])
    assert sorted((r["h"], r["T_d_star"]) for r in m.delay) == [(0.1, 0.91), (0.2, 0.83), (0.3, 0.69)]
    assert len(m.cells) == 1


def test_seed_agreement_table_shows_both_predictions():
    """A study compared with a sweep: one row per prediction, mean-square stable and predicted to
    settle, with the counts of the two rules as written in its agreement blocks."""
    from workbench.report.margins import seed_agreement_table
    ms = {"cells": 90, "predicted_stable_cells": 76, "predicted_stable_min_share": 0.05, "all_fail_cells": 13,
          "all_fail_predicted_unstable": 13, "false_alarms": 1, "holds": False}
    st = dict(ms, predicted_stable_cells=66, predicted_stable_min_share=1.0, false_alarms=5, holds=True)
    t = seed_agreement_table(SimpleNamespace(mean_square_agreement=ms, settling_agreement=st))
    assert t.rows == [["mean-square stable", 90, 76, "0.05", "13 of 13", 1, "no"],
                      ["predicted to settle", 90, 66, "1", "13 of 13", 5, "yes"]]
    assert seed_agreement_table(SimpleNamespace(cells=[])) is None
