"""The controller variants: one table that the CLI choices, the sweeps and the report all read.

Each variant is the default design with a few fields changed, so every baseline runs through the
same symbolic controller, closed loop and generated C.  ``case_study`` marks the variants the
report's case study compares (the chapter's Fig. 2 and its baselines).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from workbench.base.errors import SpecError
from workbench.spec.specs import ControllerDesign, Scenario


@dataclass(frozen=True)
class Variant:
    name: str
    description: str
    changes: dict[str, Any] = field(default_factory=dict)
    case_study: bool = True


VARIANTS: dict[str, Variant] = {v.name: v for v in (
    Variant("default", "the scenario's controller as given"),
    Variant("literal", "the chapter's algorithm read literally: tau1 of eq. (29), c of eq. (39), the root (40)",
            {"reading": "literal", "tau2_law": "root"}),
    Variant("fixed-ustar", "U = U* (knows the true model), no adaptation",
            {"adaptation": "off", "initial_U": "ustar"}),
    Variant("fixed-zero", "U = 0, no adaptation", {"adaptation": "off", "initial_U": "zero"}),
    Variant("no-predictor", "the delayed sample used as if it were current", {"predictor": False}),
    Variant("root-law", "tau_2 by the chapter's root (40) with the fallback (60) (the earlier default law)",
            {"tau2_law": "root"}, case_study=False),
    Variant("unweighted-gain", "the normalised gain without the regressor weighting (W = I, gamma_c = 1.6: the "
            "earlier default gain)", {"gain_weights": 1.0, "velocity_scale": 1.0, "gamma_c": 1.6}, case_study=False),
    Variant("paper-gain", "the chapter's scalar gain Gamma_i = alpha I of eq. (43), no leakage or projection",
            {"gain": "paper", "leakage": 0.0, "projection_radius": 0.0}, case_study=False),
)}

CONTROLLER_VARIANTS: tuple[str, ...] = tuple(VARIANTS)
CASE_STUDY_VARIANTS: tuple[str, ...] = tuple(n for n, v in VARIANTS.items() if v.case_study)


def variant(name: str) -> Variant:
    try:
        return VARIANTS[name]
    except KeyError:
        raise SpecError("controller", f"unknown controller variant {name!r} "
                                      f"(valid: {', '.join(CONTROLLER_VARIANTS)})") from None


def apply_variant(design: ControllerDesign, name: str) -> ControllerDesign:
    """``design`` with the changes of variant ``name``."""
    changes = variant(name).changes
    return design.replace(**changes) if changes else design


def apply_controller_variant(scenario: Scenario, name: str) -> Scenario:
    """``scenario`` with its controller changed to variant ``name``."""
    return scenario.replace(controller=apply_variant(scenario.controller, name))
