"""One place where the analysis runs a closed loop: ``run(scenario, variant, engine)``.

It is :func:`workbench.simulate.simulate` (``auto`` -> generated C when a compiler works).
"""

from __future__ import annotations

from ..results import SimulationResult
from ..specs import Scenario


def run(scenario: Scenario, variant: str = "default", engine: str = "vm") -> SimulationResult:
    """Simulate ``scenario`` with the controller ``variant``."""
    from ..simulate import simulate
    return simulate(scenario, variant, engine=engine)
