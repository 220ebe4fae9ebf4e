"""The report draws the linearised study's predicted boundary over a sweep's simulated cells,
from saved results alone."""

from __future__ import annotations

from workbench.cli.main import main


def test_report_from_a_sweep_and_a_stability_study_shows_the_predicted_boundary(tmp_path):
    grid = ["--scenario", "paper-hold", "--h", "0.3", "--delay-steps", "0,8", "--controller", "fixed-zero"]
    assert main(["sweep", *grid, "--seeds", "1", "--out", str(tmp_path / "S")]) == 0
    assert main(["stability", *grid, "--no-certificate", "--out", str(tmp_path / "P")]) == 0
    assert main(["report", "--from", str(tmp_path / "S"), str(tmp_path / "P"), "--out", str(tmp_path / "R")]) == 0
    md = (tmp_path / "R" / "report.md").read_text()
    # drawn in the map section
    sec = md[md.index("## Stability map over (h, T_d)"):]
    sec = sec[sec.index("Predicted stability boundary over the map"):]
    assert "Grid: h = 0.3 s; d = 0, 8 samples; controllers: fixed-zero" in sec
    assert (tmp_path / "R" / "figures" / "predicted_boundary.png").stat().st_size > 10_000
    # the agreement row: 2 cells; the simulation (not this test) decides which are unstable
    row = next(ln for ln in sec.splitlines() if ln.startswith("| fixed-zero |"))
    assert row.split("|")[2].strip() == "2"
