"""Report sections drawn from the analysis and verification modules (prediction bounds,
verification and errata, stability map, influence ranking)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from .report import Section
from .specs import Scenario


def analysis_sections(sc: Scenario, root: Path, data: Path, *, full: bool,
                      step: Callable[[str], None]) -> list[Section]:
    return []
