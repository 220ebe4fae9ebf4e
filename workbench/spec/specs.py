"""Specifications: plain, validated, serialisable data (docs/architecture.md).

Every spec validates itself on construction and raises :class:`SpecError` naming the field
(``controller.Kp``, ``delay.amplitude`` ...).  ``Scenario`` bundles them and loads from TOML
(see :mod:`workbench.spec.scenario`).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from workbench.base.checks import (check_bool, check_choice, check_int, check_list, check_matrix,
                                   check_number, check_string, check_table, check_vector)
from workbench.base.errors import SpecError, unknown_key
from workbench.spec.params import VehicleParams, vehicle_preset

READINGS = ("default", "literal")
ADAPTATIONS = ("measured", "residual", "ideal", "off")
GAINS = ("normalized", "paper")
ROOT_SIGNS = ("plus", "minus", "oppose-residual", "none")
TAU2_LAWS = ("vertex", "root")
ANTI_WINDUP = ("freeze", "off")
# the weighting of the normalised gain (docs/controller.md, "The gain"): block weights w_i in the
# order of the regressor blocks phi_1..6 = nu_i nu, phi_7 = nu, phi_8..13 = |nu_i| nu, phi_14, phi_15
# (restoring), and the velocity scales s_j of the 6 DOF [m/s, rad/s] the velocities are measured in
DEFAULT_GAIN_WEIGHTS = (0.1,) * 6 + (1.0,) + (0.1,) * 6 + (0.1, 0.1)
DEFAULT_VELOCITY_SCALE = (0.1, 0.1, 0.1, 1.0, 1.0, 1.0)
DELAY_PATTERNS = ("none", "uniform", "periodic", "list", "pmf")
LOSS_MODELS = ("bernoulli", "gilbert-elliott")
PMF_SUM_TOL = 1e-9     # |sum of a pmf's probabilities - 1| allowed
INTEGRATORS = ("rk4", "rk4-euler-angles", "euler")
REFERENCE_KINDS = ("paper-descent", "hold")


# a delay in seconds within this many periods of a whole number of periods is that whole number
# (0.3 / 0.1 = 2.9999999999999996 is 3 periods, not 2 and a fraction 1 - 4e-16)
SNAP_PERIODS = 1e-9


def seconds_to_steps(T: float, h: float) -> tuple[int, float]:
    """T = (k + f) h with k whole periods and the fraction f in [0, 1)."""
    r = float(T) / float(h)
    k = int(np.floor(r + SNAP_PERIODS))
    f = r - k
    return k, (0.0 if f < SNAP_PERIODS else f)


def check_grid(h, delay_steps, delay_s) -> None:
    """A study grid's sampling times and delays: h in (0, 2] s, the delays either as whole periods
    (>= 0) or in seconds (in [0, 1000] s, at most 500 periods at every h), never both."""
    if not h or any(not (0 < float(v) <= 2) for v in h):
        raise SpecError("h", "needs at least one value in (0, 2]")
    if delay_s:
        if delay_steps:
            raise SpecError("delay_s", "is exclusive with delay_steps: give the delays in seconds or in samples")
        if any(not (np.isfinite(float(T)) and 0.0 <= float(T) <= 1000.0) for T in delay_s):
            raise SpecError("delay_s", "every value must be in [0, 1000] s")
        for hv in h:
            k = max(seconds_to_steps(T, hv)[0] for T in delay_s)
            if k > 500:
                raise SpecError("delay_s", f"{max(delay_s):g} s is {k} periods at h = {hv:g} s, beyond 500")
    elif not delay_steps or any(int(d) < 0 for d in delay_steps):
        raise SpecError("delay_steps", "needs at least one value >= 0")


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


class _Spec:
    """Mixin: dict/JSON round trip and ``from_mapping`` with unknown-key detection."""

    SECTION = ""

    def to_dict(self) -> dict[str, Any]:
        out = {}
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, _Spec):
                v = v.to_dict()
            out[f.name] = v
        return out

    @classmethod
    def from_mapping(cls, data: dict[str, Any] | None, section: str | None = None):
        section = cls.SECTION if section is None else section
        data = dict(check_table(section or "scenario", data if data is not None else {}))
        valid = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
        for k in data:
            if not isinstance(k, str) or k not in valid:
                raise unknown_key(section, str(k), valid)
        return cls(**data)

    def replace(self, **changes: Any):
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]


@dataclass(frozen=True)
class ControllerDesign(_Spec):
    """Design of the digital adaptive controller (Section 8 of the chapter).

    h:            sampling period [s], 1e-6 <= h <= 2
    Kp, Kv:       design matrices of eqs. (23), (29): a scalar (times I), a diagonal 6-vector or 6x6,
                  entries at most 1e6 in magnitude.
                  Kp symmetric positive definite, Kv symmetric positive semidefinite.
    m_lower:      the lower bound M_lower of M: "M" (exact), "M_RB" (rigid body, Section 8) or a
                  scale 0 < s <= 1 giving s*M
    reading:      "default" (docs/controller.md) or "literal" (eqs. (29), (38), (39) as printed)
    adaptation:   "measured" (default), "residual", "ideal" (true plant, analysis only) or "off"
    gain:         "normalized" (mass-scaled, normalised, delay-aware) or "paper" (Gamma_i = alpha_i I)
    alpha:        paper gain alpha_i (scalar or 15 values, 0..1e6), used when gain = "paper"
    gamma_max, gamma_c: gamma(d) = min(gamma_max, gamma_c/(d+1)^2) for gain = "normalized"
                  (0 <= gamma_max <= 2, 0 <= gamma_c <= 1e6)
    gain_weights, velocity_scale: the weighting W of the normalised gain (docs/controller.md, "The gain"):
                  Gamma = gamma(d) M_lower M_lower^T W / (2 h^2 (1 + Phi^T W Phi)), W diagonal with
                  w_i / s_j^2 on entry j of phi_7 = nu, w_i / (s_i s_j)^2 on entry j of nu_i nu and
                  |nu_i| nu, w_i on the restoring blocks: the regressor measured with the velocities
                  in units of s, so that the drag is learned as drag, not as a constant offset.
                  gain_weights: w_i, a number or 15 values, 0 < w_i <= 1e6 (default 0.1, 1 for
                  phi_7); velocity_scale: s_j, a number or 6 values, 1e-3 <= s_j <= 1e3 (default
                  0.1 m/s in surge, sway, heave, 1 rad/s in roll, pitch, yaw).  Both 1: W = I,
                  the unweighted gain (the earlier default, variant "unweighted-gain")
    projection_radius: Frobenius radius of the ball around the initial U_i (0 = off, at most 1e9), Section 7.2
    leakage:      sigma-modification U <- U - leakage*(U - U_0) per step (0 = off); default 1e-3
                  bounds the parameter drift under noise (|U| 222 -> 29 after 1 h at
                  noise std 0.05, tracking unchanged)
    tau2_law:     the second component tau_2 of eq. (28), x = M_lower^{-1} tau_2:
                  "vertex" (default): x = -kappa b/(2a), a step of kappa towards the vertex of the
                  designed quadratic, i.e. the fallback (60) scaled by kappa; linear in nu~, no switch
                  (docs/controller.md, "Smooth commands");
                  "root": the chapter's root (40) with the fallback (60) where the discriminant is
                  negative (the earlier default; sign from root_sign)
    tau2_step:    kappa, the step of the vertex law, 0 < kappa <= 1: designed nu~_{n+1} = (1 - kappa)(I - h Kv_bar) nu~_n;
                  1 is (60) itself (dead-beat in nu~), the default 0.5 halves the command's
                  answer to each prediction innovation
    root_sign:    sign of the square root in eq. (40) for tau2_law = "root": "plus", "minus" or
                  "oppose-residual"; "none" leaves the root term out (x = -b/(2a) at every sample:
                  the law the fallback (60) gives, the vertex law with kappa = 1)
    initial_U:    "zero", "ustar" or a number s (s*U*, |s| <= 1e3)
    predictor:    false uses the delayed sample as if current (baseline)
    predictor_U:  the r(U) the predictor (12)-(16) chains: "adaptive" (the current U, default) or
                  "ustar" (U* of the true plant: analysis only, it measures what the adaptive
                  model's error costs in the prediction)
    safe_command: the command on a controller fault (status != 0): "hold" (the last valid tau,
                  default) or "zero"
    hold_steps:   consecutive steps without a valid sample the controller bridges by predicting
                  from the last valid one before it declares a fault: "auto" (= D_max, the
                  predictor's reach, which binds anyway) or an integer >= 0
    stuck_samples: k, consecutive suspect samples (frozen, or beyond innovation_bound) after which
                  the controller declares the sensor stuck (status SENSOR_STUCK); an integer
                  0..1e6, 0 = the check off; default 5 (docs/safety.md)
    innovation_bound: a sample is suspect when |y_i - x_hat_i(t_s)| exceeds this for some entry i,
                  x_hat(t_s) the controller's own prediction for the sample's time: "off" (default)
                  or a number or 12 values > 0 [m, rad, m/s, rad/s] (healthy loops stay below 0.1 on
                  the case study, 0.6 at h = 0.3 s: docs/safety.md)
    anti_windup:  the adaptation while the command is saturated: "freeze" (default: no adaptation
                  step from a sample that shows the effect of a saturated command) or "off" (adapt
                  as if the command had been delivered: the earlier behaviour)
    """

    SECTION = "controller"
    h: float = 0.1
    Kp: Any = 1.0
    Kv: Any = 1.0
    m_lower: Any = "M"
    reading: str = "default"
    adaptation: str = "measured"
    gain: str = "normalized"
    alpha: Any = 1e-3
    gamma_max: float = 0.5
    gamma_c: float = 1.0
    gain_weights: Any = DEFAULT_GAIN_WEIGHTS
    velocity_scale: Any = DEFAULT_VELOCITY_SCALE
    projection_radius: float = 0.0
    leakage: float = 1e-3
    tau2_law: str = "vertex"
    tau2_step: float = 0.5
    root_sign: str = "plus"
    initial_U: Any = "zero"
    predictor: bool = True
    predictor_U: str = "adaptive"
    safe_command: str = "hold"
    hold_steps: Any = "auto"
    stuck_samples: int = 5
    innovation_bound: Any = "off"
    anti_windup: str = "freeze"

    def __post_init__(self) -> None:
        s = self.SECTION
        _set(self, "h", check_number(f"{s}.h", self.h, min=1e-6, max=2.0))
        _set(self, "Kp", check_matrix(f"{s}.Kp", self.Kp, (6, 6), scalar_ok=True, diagonal_ok=True, spd=True,
                                      max_abs=1e6))
        _set(self, "Kv", check_matrix(f"{s}.Kv", self.Kv, (6, 6), scalar_ok=True, diagonal_ok=True, psd=True,
                                      max_abs=1e6))
        ml = self.m_lower
        if isinstance(ml, str):
            check_choice(f"{s}.m_lower", ml, ("M", "M_RB"))
        else:
            if not isinstance(ml, (int, float, np.integer, np.floating)) or isinstance(ml, bool):
                raise SpecError(f"{s}.m_lower", "must be \"M\", \"M_RB\" or a scale in (0, 1]")
            _set(self, "m_lower", check_number(f"{s}.m_lower", ml, min=0.0, min_open=True, max=1.0))
        check_choice(f"{s}.reading", self.reading, READINGS)
        check_choice(f"{s}.adaptation", self.adaptation, ADAPTATIONS)
        check_choice(f"{s}.gain", self.gain, GAINS)
        a = check_vector(f"{s}.alpha", self.alpha, 15, scalar_ok=True, max_abs=1e6)
        if np.any(a < 0):
            raise SpecError(f"{s}.alpha", "must be >= 0 (Gamma_i = alpha_i I >= 0, eq. (43))")
        _set(self, "alpha", a)
        _set(self, "gamma_max", check_number(f"{s}.gamma_max", self.gamma_max, min=0.0, max=2.0))
        _set(self, "gamma_c", check_number(f"{s}.gamma_c", self.gamma_c, min=0.0, max=1e6))
        _set(self, "gain_weights", check_vector(f"{s}.gain_weights", self.gain_weights, 15, scalar_ok=True,
                                                max_abs=1e6))
        if np.any(self.gain_weights <= 0):
            raise SpecError(f"{s}.gain_weights", "entries must be > 0 (a block of weight 0 would never adapt)")
        _set(self, "velocity_scale", check_vector(f"{s}.velocity_scale", self.velocity_scale, 6, scalar_ok=True,
                                                  min=1e-3, max=1e3))
        _set(self, "projection_radius", check_number(f"{s}.projection_radius", self.projection_radius,
                                                     min=0.0, max=1e9))
        _set(self, "leakage", check_number(f"{s}.leakage", self.leakage, min=0.0, max=1.0))
        check_choice(f"{s}.tau2_law", self.tau2_law, TAU2_LAWS)
        _set(self, "tau2_step", check_number(f"{s}.tau2_step", self.tau2_step, min=0.0, min_open=True, max=1.0))
        check_choice(f"{s}.root_sign", self.root_sign, ROOT_SIGNS)
        iu = self.initial_U
        if isinstance(iu, str):
            check_choice(f"{s}.initial_U", iu, ("zero", "ustar"))
        else:
            if not isinstance(iu, (int, float, np.integer, np.floating)) or isinstance(iu, bool):
                raise SpecError(f"{s}.initial_U", "must be \"zero\", \"ustar\" or a number s (s U*)")
            _set(self, "initial_U", check_number(f"{s}.initial_U", iu, min=-1e3, max=1e3))
        _set(self, "predictor", check_bool(f"{s}.predictor", self.predictor))
        check_choice(f"{s}.predictor_U", self.predictor_U, ("adaptive", "ustar"))
        check_choice(f"{s}.safe_command", self.safe_command, ("hold", "zero"))
        hs = self.hold_steps
        if isinstance(hs, str):
            check_choice(f"{s}.hold_steps", hs, ("auto",))
        else:
            _set(self, "hold_steps", check_int(f"{s}.hold_steps", hs, min=0, max=1_000_000))
        _set(self, "stuck_samples", check_int(f"{s}.stuck_samples", self.stuck_samples, min=0, max=1_000_000))
        ib = self.innovation_bound
        if isinstance(ib, str):
            check_choice(f"{s}.innovation_bound", ib, ("off",))
        else:
            ib = check_vector(f"{s}.innovation_bound", ib, 12, scalar_ok=True, max=1e6)
            if np.any(ib <= 0):
                raise SpecError(f"{s}.innovation_bound", "entries must be > 0 (or \"off\")")
            _set(self, "innovation_bound", ib)
        check_choice(f"{s}.anti_windup", self.anti_windup, ANTI_WINDUP)

    def M_lower(self, vehicle: VehicleParams) -> np.ndarray:
        """The lower bound M_lower (0 < M_lower <= M in the Loewner order, docs/conventions.md)."""
        if isinstance(self.m_lower, str):
            return vehicle.M.copy() if self.m_lower == "M" else vehicle.M_RB.copy()
        return float(self.m_lower) * vehicle.M


@dataclass(frozen=True)
class PlantSpec(_Spec):
    """Plant integration: one sampling period with zero-order-hold tau.

    integrator: "rk4" (fixed-step RK4 with n_sub sub-steps, attitude integrated as a unit
                quaternion, the default), "rk4-euler-angles" (the same RK4 on [eta; nu] with J(eta)
                of eq. (2)) or "euler" (one explicit Euler step per period: exactly the model the
                predictor (12)-(16) assumes; tests only)
    n_sub:      RK4 sub-steps per period, 1..200
    vehicle_draw: the plant's vehicle as drawn from the vehicle's ``[uncertainty]`` table
                (workbench.spec.uncertainty): {group: factor} for mass, inertia, added_mass,
                linear_damping, quadratic_damping (factors in (0, 2)), {"cg" | "cb": [dx, dy, dz]}
                offsets [m] of r_g and r_b.  Empty (default): the plant is the scenario's vehicle.
                Only the plant is changed: the controller, its M_lower, U* and the thrust limits
                stay designed for the scenario's (nominal) vehicle.  ``uuvwb sweep --vehicle-samples``
                sets it per case.
    """

    SECTION = "plant"
    integrator: str = "rk4"
    n_sub: int = 16
    vehicle_draw: Any = None

    def __post_init__(self) -> None:
        check_choice("plant.integrator", self.integrator, INTEGRATORS)
        _set(self, "n_sub", check_int("plant.n_sub", self.n_sub, min=1, max=200))
        from workbench.spec.uncertainty import check_vehicle_draw
        _set(self, "vehicle_draw", check_vehicle_draw({} if self.vehicle_draw is None else self.vehicle_draw))

    def to_dict(self) -> dict[str, Any]:
        out = super().to_dict()
        if not out["vehicle_draw"]:
            del out["vehicle_draw"]   # the nominal plant: the dict (and every hash of it) as before the field
        return out


@dataclass(frozen=True)
class DelaySpec(_Spec):
    """Sensor and actuator delays in samples (docs/delays.md, eq. (3)).

    sensor_steps:   d_s0, nominal sensor delay, 0..500
    pattern:        delta-d pattern: "none", "uniform" (integer uniform in [-amplitude, amplitude]),
                    "periodic" (square wave +-amplitude with period_steps), "list" (values, cycled) or
                    "pmf" (delta-d drawn i.i.d. per sample from values with probabilities, seeded)
    amplitude:      |delta d| <= amplitude (0..500); eq. (3) requires amplitude <= sensor_steps
    period_steps:   period of the "periodic" pattern, 2..1000000
    values:         delta-d values of the "list" and "pmf" patterns (a list of at most 100000 integers in
                    -500..500)
    probabilities:  the "pmf" pattern's probability of each of ``values`` (same length, each >= 0,
                    summing to 1 within 1e-9)
    actuator_steps: d_a, constant actuator delay, 0..500
    max_steps:      D_max, the history length of the compiled predictor (0..1000); 0 = 2 d_s0 + d_a + 1
    allow_beyond_eq3: accept 0 <= d <= 2 d_s0 being violated (d must stay >= 0)
    sensor_s:       the nominal sensor delay in seconds, any real 0..1000 (exclusive with
                    sensor_steps): the scenario resolves it at its h into d_s0 = floor(sensor_s / h)
                    whole periods and a fraction sensor_frac in [0, 1) (docs/delays.md)
    actuator_s:     the actuator delay in seconds, any real 0..1000 (exclusive with actuator_steps),
                    resolved the same way into d_a and actuator_frac
    resolved_h:     set by the scenario: the h the seconds were resolved at (0: not yet); the step
                    counts must then be those of the seconds
    """

    SECTION = "delay"
    sensor_steps: int = 0
    pattern: str = "none"
    amplitude: int = 0
    period_steps: int = 10
    values: Any = field(default_factory=list)
    actuator_steps: int = 0
    max_steps: int = 0
    allow_beyond_eq3: bool = False
    sensor_s: Any = None
    actuator_s: Any = None
    resolved_h: float = 0.0
    probabilities: Any = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """Without seconds (and without a pmf), the keys of a spec in samples only (its dict and JSON
        unchanged); with them, the seconds, the h they were resolved at and the step counts derived from them."""
        out = super().to_dict()
        if not self.seconds:
            for key in ("sensor_s", "actuator_s", "resolved_h"):
                out.pop(key)
        if not self.probabilities:
            out.pop("probabilities")
        return out

    def __post_init__(self) -> None:
        s = self.SECTION
        d0 = check_int(f"{s}.sensor_steps", self.sensor_steps, min=0, max=500)
        _set(self, "sensor_steps", d0)
        _set(self, "resolved_h", float(self.resolved_h))
        for key, steps in (("sensor_s", "sensor_steps"), ("actuator_s", "actuator_steps")):
            v = getattr(self, key)
            if v is None:
                continue
            _set(self, key, check_number(f"{s}.{key}", v, min=0.0, max=1000.0))
            if self.resolved_h <= 0.0:
                if getattr(self, steps) != 0:
                    raise SpecError(f"{s}.{key}", f"is exclusive with {s}.{steps}: give the delay in seconds "
                                                  "or in samples, not both")
            elif getattr(self, steps) != seconds_to_steps(getattr(self, key), self.resolved_h)[0]:
                raise SpecError(f"{s}.{steps}", f"is exclusive with {s}.{key}: give the delay in seconds "
                                                "or in samples, not both")
        # with seconds, the step counts (and the checks on them) come when the scenario resolves them
        unresolved = self.seconds and self.resolved_h <= 0.0
        check_choice(f"{s}.pattern", self.pattern, DELAY_PATTERNS)
        amp = check_int(f"{s}.amplitude", self.amplitude, min=0, max=500)
        _set(self, "amplitude", amp)
        _set(self, "period_steps", check_int(f"{s}.period_steps", self.period_steps, min=2, max=10**6))
        vals = [check_int(f"{s}.values[{i}]", v, min=-500, max=500)
                for i, v in enumerate(check_list(f"{s}.values", self.values, max_len=100_000))]
        _set(self, "values", vals)
        _set(self, "actuator_steps", check_int(f"{s}.actuator_steps", self.actuator_steps, min=0, max=500))
        _set(self, "allow_beyond_eq3", check_bool(f"{s}.allow_beyond_eq3", self.allow_beyond_eq3))
        if self.pattern in ("list", "pmf") and not vals:
            raise SpecError(f"{s}.values", f"must hold at least one delta-d value for pattern = '{self.pattern}'")
        probs = [check_number(f"{s}.probabilities[{i}]", v, min=0.0, max=1.0)
                 for i, v in enumerate(check_list(f"{s}.probabilities", self.probabilities, max_len=100_000))]
        _set(self, "probabilities", probs)
        if self.pattern == "pmf":
            if len(probs) != len(vals):
                raise SpecError(f"{s}.probabilities", f"must have one probability per value ({len(vals)} values, "
                                                      f"{len(probs)} probabilities)")
            if abs(sum(probs) - 1.0) > PMF_SUM_TOL:
                raise SpecError(f"{s}.probabilities", f"must sum to 1 (within {PMF_SUM_TOL:g}), got {sum(probs):.12g}")
        elif probs:
            raise SpecError(f"{s}.probabilities", "is only for pattern = 'pmf'")
        lo, hi = self.delta_range
        if unresolved:
            _set(self, "max_steps", check_int(f"{s}.max_steps", self.max_steps, min=0, max=1000))
            return
        if d0 + lo < 0:
            raise SpecError(f"{s}.amplitude" if self.pattern not in ("list", "pmf") else f"{s}.values",
                            f"sensor delay d = d_s0 + delta_d would be negative ({d0 + lo})")
        if not self.allow_beyond_eq3 and max(abs(lo), abs(hi)) > d0:
            raise SpecError(f"{s}.amplitude" if self.pattern not in ("list", "pmf") else f"{s}.values",
                            f"eq. (3) requires |delta_d| <= d_s0 = {d0} (found {max(abs(lo), abs(hi))}); "
                            "set allow_beyond_eq3 = true to accept it")
        ms = check_int(f"{s}.max_steps", self.max_steps, min=0, max=1000)
        _set(self, "max_steps", ms)
        if ms and ms < self.d_max_needed:
            raise SpecError(f"{s}.max_steps",
                            f"D_max = {ms} is shorter than the largest delay in the pattern plus the "
                            f"actuator delay plus one ({self.d_max_needed})")

    @property
    def delta_range(self) -> tuple[int, int]:
        if self.pattern == "none":
            return 0, 0
        if self.pattern in ("list", "pmf"):
            return min(self.values), max(self.values)
        return -self.amplitude, self.amplitude

    @property
    def seconds(self) -> bool:
        """Whether a delay is given in seconds (the closed loop then carries the fractions)."""
        return self.sensor_s is not None or self.actuator_s is not None

    @property
    def sensor_frac(self) -> float:
        """The sensor delay's fraction of a period beyond d_s0 (0 without sensor_s)."""
        if self.sensor_s is None or self.resolved_h <= 0.0:
            return 0.0
        return seconds_to_steps(self.sensor_s, self.resolved_h)[1]

    @property
    def actuator_frac(self) -> float:
        """The actuator delay's fraction of a period beyond d_a (0 without actuator_s)."""
        if self.actuator_s is None or self.resolved_h <= 0.0:
            return 0.0
        return seconds_to_steps(self.actuator_s, self.resolved_h)[1]

    def resolved(self, h: float) -> "DelaySpec":
        """This spec with its seconds resolved at the sampling period ``h`` (itself without seconds)."""
        if not self.seconds or self.resolved_h == h:
            return self
        s = self.SECTION
        ch = {"resolved_h": float(h)}
        for key, steps in (("sensor_s", "sensor_steps"), ("actuator_s", "actuator_steps")):
            v = getattr(self, key)
            if v is not None:
                k = seconds_to_steps(v, h)[0]
                if k > 500:
                    raise SpecError(f"{s}.{key}", f"{v:g} s is {k} whole periods at h = {h:g} s, beyond 500")
                ch[steps] = k
        return self.replace(**ch)

    @property
    def d_max_needed(self) -> int:
        frac = int(np.ceil(self.sensor_frac + self.actuator_frac))
        return self.sensor_steps + self.delta_range[1] + self.actuator_steps + 1 + frac

    @property
    def D_max(self) -> int:
        """History length: max_steps, or 2 d_s0 + d_a + 1 (at least what the pattern needs)."""
        return self.max_steps or max(2 * self.sensor_steps + self.actuator_steps + 1, self.d_max_needed)


@dataclass(frozen=True)
class NoiseSpec(_Spec):
    """Measurement disturbances delta-eta, delta-nu (Section 3) and sample drops.

    std:              Gaussian standard deviation, a scalar or 12 values ([eta; nu] order), 0..1e6
                      [m, rad, m/s, rad/s]
    drop_probability: probability that no sample arrives at a step, 0 <= p <= 0.999 (i.i.d., Bernoulli)
    seed:             seed of every random draw of the scenario (noise, delay pattern, drops), 0..2^63-1
    loss_model:       "bernoulli" (drop_probability) or "gilbert-elliott": a two-state link (good G,
                      bad B) losing a sample with probability loss_good in G and loss_bad in B, moving
                      G -> B with p_good_bad and B -> G with p_bad_good at each step (bursty losses;
                      drop_probability must then be 0)
    loss_good, loss_bad: the Gilbert-Elliott loss probabilities per state, 0..1 (the stationary
                      loss rate at most 0.999)
    p_good_bad, p_bad_good: the Gilbert-Elliott transition probabilities, each in (0, 1]
    """

    SECTION = "noise"
    std: Any = 0.0
    drop_probability: float = 0.0
    seed: int = 1
    loss_model: str = "bernoulli"
    loss_good: float = 0.0
    loss_bad: float = 1.0
    p_good_bad: float = 0.01
    p_bad_good: float = 0.5

    def to_dict(self) -> dict[str, Any]:
        """With the Bernoulli loss model, the keys it has (its dict and JSON unchanged)."""
        out = super().to_dict()
        if self.loss_model == "bernoulli":
            for key in ("loss_model", "loss_good", "loss_bad", "p_good_bad", "p_bad_good"):
                out.pop(key)
        return out

    @property
    def ge_stationary_bad(self) -> float:
        """The Gilbert-Elliott chain's stationary probability of the bad state, p_GB / (p_GB + p_BG)."""
        return self.p_good_bad / (self.p_good_bad + self.p_bad_good)

    @property
    def loss_rate(self) -> float:
        """The stationary probability that a sample is lost."""
        if self.loss_model == "bernoulli":
            return self.drop_probability
        pb = self.ge_stationary_bad
        return (1.0 - pb) * self.loss_good + pb * self.loss_bad

    def __post_init__(self) -> None:
        a = check_vector("noise.std", self.std, 12, scalar_ok=True, max_abs=1e6)
        if np.any(a < 0):
            raise SpecError("noise.std", "must be >= 0")
        _set(self, "std", a)
        _set(self, "drop_probability", check_number("noise.drop_probability", self.drop_probability,
                                                    min=0.0, max=0.999))
        _set(self, "seed", check_int("noise.seed", self.seed, min=0, max=2**63 - 1))
        check_choice("noise.loss_model", self.loss_model, LOSS_MODELS)
        for key in ("loss_good", "loss_bad"):
            _set(self, key, check_number(f"noise.{key}", getattr(self, key), min=0.0, max=1.0))
        for key in ("p_good_bad", "p_bad_good"):
            _set(self, key, check_number(f"noise.{key}", getattr(self, key), min=0.0, min_open=True, max=1.0))
        if self.loss_model == "gilbert-elliott":
            if self.drop_probability:
                raise SpecError("noise.drop_probability", "must be 0 with loss_model = 'gilbert-elliott' (the "
                                                          "link's losses are loss_good / loss_bad)")
            if self.loss_rate > 0.999:
                raise SpecError("noise.loss_bad", f"the stationary loss rate would be {self.loss_rate:.6g}, "
                                                  "above 0.999")


@dataclass(frozen=True)
class ReferenceSpec(_Spec):
    """Path reference eta_r(t), eta_r_dot(t) (Section 5).

    kind:    "paper-descent" (hold start, then a quintic move by delta over [t_start, t_end], then
             hold: the case study of Section 9) or "hold" (constant start)
    start:   eta_r before the manoeuvre [m, rad], 6 numbers, |x| <= 1e6
    delta:   displacement of the manoeuvre [m, rad], 6 numbers, |x| <= 1e6
    t_start, t_end: manoeuvre window [s], 0 <= t_start < t_end <= 1e6
    """

    SECTION = "reference"
    kind: str = "paper-descent"
    start: Any = (1.0, 1.0, 1.0, 0.0, 0.0, 0.0)
    delta: Any = (2.0, 1.0, 3.0, 0.0, 0.0, 0.0)
    t_start: float = 10.0
    t_end: float = 30.0

    def __post_init__(self) -> None:
        check_choice("reference.kind", self.kind, REFERENCE_KINDS)
        _set(self, "start", check_vector("reference.start", self.start, 6, max_abs=1e6))
        _set(self, "delta", check_vector("reference.delta", self.delta, 6, max_abs=1e6))
        t0 = check_number("reference.t_start", self.t_start, min=0.0, max=1e6)
        t1 = check_number("reference.t_end", self.t_end, min=0.0, max=1e6)
        if t1 <= t0:
            raise SpecError("reference.t_end", f"must be > reference.t_start ({t0}), got {t1}")
        _set(self, "t_start", t0)
        _set(self, "t_end", t1)

    @property
    def moves(self) -> bool:
        """Whether the reference moves: a manoeuvre kind with a displacement that is not zero."""
        return self.kind != "hold" and bool(np.any(np.asarray(self.delta, float) != 0.0))


@dataclass(frozen=True)
class LimitsSpec(_Spec):
    """When a run counts as diverged (it then stops and is reported, never silently clamped).

    max_pos_err_m:   position error norm above which the run is diverged [m], 0 < x <= 1e9
    max_state:       any |state| above this is diverged (also catches NaN/inf), 0 < x <= 1e12
    settle_tol_m:    position error that counts as settled for ``transient_s`` [m], 0 < x <= 1e6
    """

    SECTION = "limits"
    max_pos_err_m: float = 50.0
    max_state: float = 1e4
    settle_tol_m: float = 0.05

    def __post_init__(self) -> None:
        _set(self, "max_pos_err_m", check_number("limits.max_pos_err_m", self.max_pos_err_m, min=0.0, min_open=True,
                                                 max=1e9))
        _set(self, "max_state", check_number("limits.max_state", self.max_state, min=0.0, min_open=True, max=1e12))
        _set(self, "settle_tol_m", check_number("limits.settle_tol_m", self.settle_tol_m, min=0.0, min_open=True,
                                                max=1e6))


@dataclass(frozen=True)
class AcceptanceSpec(_Spec):
    """What a run must do to be classed ``stable`` (docs/acceptance.md).

    A run is ``unstable`` when it diverged or faulted, or when its error envelope keeps growing
    over the settle window (the growth test below); ``bounded-poor`` when it stayed bounded but
    the rms position error or the rms attitude error over the settle window exceeds its
    tolerance; else ``stable``.

    position_tol_m:    rms position error |eta_1:3 - eta_r,1:3| over the settle window that a
                       stable run may not exceed [m], 0 < x <= 1e6 (default 0.1 m: an
                       inspection ROV holding station a fifth of its length from the spot)
    attitude_tol_rad:  the same for the attitude error |eta_4:6 - eta_r,4:6| [rad], 0 < x <= 3.15
                       (default 0.05 rad, 2.9 deg: a camera image that barely tilts, and a
                       heading error that moves a target 1.5 m away by 7.5 cm)
    window_s:          the settle window: the last ``window_s`` seconds of the run [s],
                       0 < x <= 1e5 (default 20 s); a shorter run is judged over all of it
    growth_rate_per_s: the growth test: the peaks of each error (position, attitude) in ten
                       equal parts of the window are fitted by a straight line in log scale; a
                       slope above this rate [1/s] makes the run ``unstable`` (default 0.01 /s:
                       an envelope that doubles within 69 s), 0 <= x <= 1e3 ...
    growth_fit_r2:     ... when the line explains at least this share of the peaks' variation
                       (R^2, 0..1, default 0.9: a steady exponential trend, not noise) ...
    growth_floor:      ... and the error's peak in the last part is at least this fraction of
                       its tolerance (0..1, default 0.01: an error below 1 % of the tolerance
                       is settled, whatever its trend in rounding noise)
    """

    SECTION = "acceptance"
    position_tol_m: float = 0.1
    attitude_tol_rad: float = 0.05
    window_s: float = 20.0
    growth_rate_per_s: float = 0.01
    growth_fit_r2: float = 0.9
    growth_floor: float = 0.01

    def __post_init__(self) -> None:
        s = self.SECTION
        _set(self, "position_tol_m", check_number(f"{s}.position_tol_m", self.position_tol_m, min=0.0,
                                                  min_open=True, max=1e6))
        _set(self, "attitude_tol_rad", check_number(f"{s}.attitude_tol_rad", self.attitude_tol_rad, min=0.0,
                                                    min_open=True, max=3.15))
        _set(self, "window_s", check_number(f"{s}.window_s", self.window_s, min=0.0, min_open=True, max=1e5))
        _set(self, "growth_rate_per_s", check_number(f"{s}.growth_rate_per_s", self.growth_rate_per_s, min=0.0,
                                                     max=1e3))
        _set(self, "growth_fit_r2", check_number(f"{s}.growth_fit_r2", self.growth_fit_r2, min=0.0, max=1.0))
        _set(self, "growth_floor", check_number(f"{s}.growth_floor", self.growth_floor, min=0.0, max=1.0))


ACTUATOR_MODELS = ("ideal", "thrusters")
TAU_LIMITS = ("auto", "none")


@dataclass(frozen=True)
class ActuatorSpec(_Spec):
    """How tau reaches the vehicle (docs/vehicles.md, "Thrusters and allocation").

    model:      "ideal" (the chapter's free 6-DOF tau, the default) or "thrusters" (tau allocated to
                the vehicle's thruster table, saturated at each thruster's limits; the plant receives
                T sat(f))
    weights:    allocation weights W (f^T W f is minimised): a number or one value > 0 per thruster
    iterations: fixed active-set iterations of the allocation (bounded least squares); 0 = 2 n + 2
                for n thrusters
    tau_limit:  the attainable wrench the controller step saturates its command at (docs/safety.md):
                "auto" (default): the thruster table's (the allocation's thrusts within their limits,
                the command T f), no limit on a vehicle without one; a number or 6 values > 0 [N, N,
                N, N m, N m, N m]: a stated box |tau_i| <= tau_limit_i (model "ideal" only); "none":
                no limit (the chapter's free tau, for analysis)
    """

    SECTION = "actuators"
    model: str = "ideal"
    weights: Any = 1.0
    iterations: int = 0
    tau_limit: Any = "auto"

    def __post_init__(self) -> None:
        check_choice("actuators.model", self.model, ACTUATOR_MODELS)
        if isinstance(self.weights, (list, tuple, np.ndarray)):
            w = check_list("actuators.weights", self.weights, min_len=1, max_len=64)
            _set(self, "weights", check_vector("actuators.weights", w, len(w), min=1e-12, max=1e12).tolist())
        else:
            _set(self, "weights", check_number("actuators.weights", self.weights, min=0.0, min_open=True, max=1e12))
        _set(self, "iterations", check_int("actuators.iterations", self.iterations, min=0, max=64))
        tl = self.tau_limit
        if isinstance(tl, str):
            check_choice("actuators.tau_limit", tl, TAU_LIMITS)
        else:
            tl = check_vector("actuators.tau_limit", tl, 6, scalar_ok=True, max=1e9)
            if np.any(tl <= 0):
                raise SpecError("actuators.tau_limit", "entries must be > 0 [N, N m] (or \"auto\", \"none\")")
            if self.model == "thrusters":
                raise SpecError("actuators.tau_limit", "a stated limit needs model = \"ideal\"; with thrusters "
                                                       "the thruster table is the limit (\"auto\")")
            _set(self, "tau_limit", tl)
        if self.model == "thrusters" and tl == "none":
            raise SpecError("actuators.tau_limit", "\"none\" needs model = \"ideal\"; thrusters always "
                                                   "saturate at their limits (\"auto\")")

    def weight_vector(self, n: int) -> np.ndarray:
        w = np.asarray(self.weights, dtype=float)
        if w.ndim == 0:
            return np.full(n, float(w))
        if w.shape != (n,):
            raise SpecError("actuators.weights", f"must have one value per thruster ({n}), got {w.size}")
        return w


@dataclass(frozen=True)
class CurrentSpec(_Spec):
    """Ocean current in NED (docs/vehicles.md, "Ocean current"): off by default.

    velocity:  V_c, constant current in NED [m/s] (x north, y east, z down)
    amplitude: slow variation V_c(t) = velocity + amplitude sin(2 pi t / period_s) [m/s]
    period_s:  period of the variation [s] (>= 10 h: slowly varying; the plant holds V_c over each period h)
    The current enters eq. (1) through the relative velocity nu_r = nu - [R^T V_c; 0] in the
    hydrodynamic terms (added mass, C_A, D), Fossen's formulation.
    """

    SECTION = "current"
    velocity: Any = (0.0, 0.0, 0.0)
    amplitude: Any = (0.0, 0.0, 0.0)
    period_s: float = 600.0

    def __post_init__(self) -> None:
        _set(self, "velocity", check_vector("current.velocity", self.velocity, 3, min=-5.0, max=5.0))
        _set(self, "amplitude", check_vector("current.amplitude", self.amplitude, 3, min=-5.0, max=5.0))
        if np.max(np.abs(self.velocity) + np.abs(self.amplitude)) > 5.0:
            raise SpecError("current.amplitude", "velocity + amplitude above 5 m/s is outside what the vehicle "
                                                 "models cover")
        _set(self, "period_s", check_number("current.period_s", self.period_s, min=0.0, min_open=True, max=1e7))

    @property
    def enabled(self) -> bool:
        return bool(np.any(self.velocity != 0) or np.any(self.amplitude != 0))

    def table(self, h: float, steps: int) -> np.ndarray:
        """V_c(t_n) for n = 0..steps-1, shape (steps, 3)."""
        t = np.arange(steps) * h
        return self.velocity[None, :] + self.amplitude[None, :] * np.sin(2 * np.pi * t / self.period_s)[:, None]


def _step_list(field_name: str, value: Any) -> tuple[int, ...]:
    """A sorted tuple of distinct step indices n >= 0 (integers, not strings or booleans)."""
    items = check_list(field_name, value)
    return tuple(sorted({check_int(f"{field_name}[{i}]", v, min=0, max=10**9) for i, v in enumerate(items)}))


@dataclass(frozen=True)
class FaultSpec(_Spec):
    """Faults injected into the sensor link (each is detected, counted and bridged by the controller).

    nan_samples:          steps n whose arriving sample is NaN in every entry
    out_of_range_samples: steps n whose arriving sample is 1e7 in every entry (beyond the
                          controller's measurement range Y_LIMIT)
    late_samples:         steps n at which an old sample arrives instead of the due one (its stamp
                          older than the last valid one: out of order); its delay is the previous
                          step's plus ``late_by_steps``, at most D_max
    late_by_steps:        >= 1
    blackout_start:       first step of a sensor blackout (no sample arrives) ...
    blackout_steps:       ... lasting this many steps (0 = none)
    delay_spikes:         steps n whose sample arrives with the delay D_max + spike_steps (beyond D_max)
    spike_steps:          >= 1
    stuck_start:          first step of a stuck sensor (its samples keep arriving, on time, but
                          every entry reads stuck_value) ...
    stuck_steps:          ... lasting this many steps (0 = none)
    stuck_value:          the value the stuck sensor reads, |v| <= 1e6 (default 0)
    """

    SECTION = "faults"
    nan_samples: Any = ()
    out_of_range_samples: Any = ()
    late_samples: Any = ()
    late_by_steps: int = 2
    blackout_start: int = 0
    blackout_steps: int = 0
    delay_spikes: Any = ()
    spike_steps: int = 1
    stuck_start: int = 0
    stuck_steps: int = 0
    stuck_value: float = 0.0

    def __post_init__(self) -> None:
        s = self.SECTION
        for name in ("nan_samples", "out_of_range_samples", "late_samples", "delay_spikes"):
            _set(self, name, _step_list(f"{s}.{name}", getattr(self, name)))
        _set(self, "late_by_steps", check_int(f"{s}.late_by_steps", self.late_by_steps, min=1, max=10**6))
        _set(self, "blackout_start", check_int(f"{s}.blackout_start", self.blackout_start, min=0, max=10**9))
        _set(self, "blackout_steps", check_int(f"{s}.blackout_steps", self.blackout_steps, min=0, max=10**9))
        _set(self, "spike_steps", check_int(f"{s}.spike_steps", self.spike_steps, min=1, max=10**6))
        _set(self, "stuck_start", check_int(f"{s}.stuck_start", self.stuck_start, min=0, max=10**9))
        _set(self, "stuck_steps", check_int(f"{s}.stuck_steps", self.stuck_steps, min=0, max=10**9))
        _set(self, "stuck_value", check_number(f"{s}.stuck_value", self.stuck_value, min=-1e6, max=1e6))

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in super().to_dict().items()}

    @property
    def any(self) -> bool:
        return bool(self.nan_samples or self.out_of_range_samples or self.late_samples or self.delay_spikes
                    or self.blackout_steps or self.stuck_steps)

    def check_steps(self, steps: int) -> None:
        """Every listed step must fall inside the run (0 <= n < steps)."""
        for name in ("nan_samples", "out_of_range_samples", "late_samples", "delay_spikes"):
            v = getattr(self, name)
            if v and v[-1] >= steps:
                raise SpecError(f"{self.SECTION}.{name}", f"step {v[-1]} is beyond the run's {steps} steps")
        if self.blackout_steps and self.blackout_start >= steps:
            raise SpecError(f"{self.SECTION}.blackout_start", f"step {self.blackout_start} is beyond the run's "
                                                               f"{steps} steps")
        if self.stuck_steps and self.stuck_start >= steps:
            raise SpecError(f"{self.SECTION}.stuck_start", f"step {self.stuck_start} is beyond the run's "
                                                            f"{steps} steps")


@dataclass(frozen=True)
class Scenario(_Spec):
    """A complete, reproducible simulation case.

    name, description: free text (name non-empty, at most 200 characters)
    vehicle:      preset name (``uuvwb vehicle list``) or a vehicle file (``*.toml``; relative paths are
                  taken relative to the scenario file, see workbench.spec.params)
    duration_s:   simulated time [s], 0 < duration_s <= 1e5; steps = round(duration_s / controller.h)
                  (the command line also caps steps, default 10^6: ``--max-steps``)
    eta0, nu0:    initial state [m, rad], [m/s, rad/s], 6 numbers each, |x| <= 1e6, pitch away from +-90 deg
    controller, plant, delay, noise, reference, limits, actuators, current: the sub-specs above
    faults:       sensor-link faults injected into the run (FaultSpec; none by default)
    acceptance:   what the run must do to be classed stable (AcceptanceSpec)
    """

    SECTION = ""
    name: str = "unnamed"
    description: str = ""
    vehicle: str = "bluerov2_heavy"
    duration_s: float = 60.0
    eta0: Any = (1.1, 1.1, 1.1, 0.1, 0.1, 0.1)
    nu0: Any = (0.1, 0.1, 0.1, 0.1, 0.1, 0.1)
    controller: ControllerDesign = field(default_factory=ControllerDesign)
    plant: PlantSpec = field(default_factory=PlantSpec)
    delay: DelaySpec = field(default_factory=DelaySpec)
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    reference: ReferenceSpec = field(default_factory=ReferenceSpec)
    limits: LimitsSpec = field(default_factory=LimitsSpec)
    actuators: ActuatorSpec = field(default_factory=ActuatorSpec)
    current: CurrentSpec = field(default_factory=CurrentSpec)
    faults: FaultSpec = field(default_factory=FaultSpec)
    acceptance: AcceptanceSpec = field(default_factory=AcceptanceSpec)

    SUBSPECS = {"controller": ControllerDesign, "plant": PlantSpec, "delay": DelaySpec,
                "noise": NoiseSpec, "reference": ReferenceSpec, "limits": LimitsSpec,
                "actuators": ActuatorSpec, "current": CurrentSpec, "faults": FaultSpec,
                "acceptance": AcceptanceSpec}

    def __post_init__(self) -> None:
        check_string("name", self.name, max_len=200)
        check_string("description", self.description, allow_empty=True, max_len=10_000)
        check_string("vehicle", self.vehicle, max_len=4096)
        from workbench.spec.params import resolve_vehicle_ref
        _set(self, "vehicle", resolve_vehicle_ref(self.vehicle))
        vehicle_preset(self.vehicle).require_fully_actuated()  # validates the name or the file
        d = check_number("duration_s", self.duration_s, min=0.0, min_open=True, max=1e5)
        _set(self, "duration_s", d)
        eta0 = check_vector("eta0", self.eta0, 6, max_abs=1e6)
        if abs(np.cos(eta0[4])) < 1e-3:
            raise SpecError("eta0", "pitch theta must stay away from +-90 deg (zyx Euler singularity)")
        _set(self, "eta0", eta0)
        _set(self, "nu0", check_vector("nu0", self.nu0, 6, max_abs=1e6))
        for key, cls in self.SUBSPECS.items():
            v = getattr(self, key)
            if isinstance(v, dict):
                _set(self, key, cls.from_mapping(v, key))
            elif not isinstance(v, cls):
                raise SpecError(key, f"must be a table, got {type(v).__name__}")
        if self.steps < 1:
            raise SpecError("duration_s", f"must cover at least one sampling period h = {self.controller.h}")
        _set(self, "delay", self.delay.resolved(float(self.controller.h)))
        if self.delay.actuator_frac > 0.0 and self.actuators.model == "thrusters":
            raise SpecError("delay.actuator_s", "a fraction of a period needs actuators.model = 'ideal' (the "
                                                "thrusters' lag is discretised over whole periods)")
        h = float(self.controller.h)
        if self.current.period_s < 10.0 * h:
            raise SpecError("current.period_s", f"must be at least 10 sampling periods (10 h = {10 * h:g} s): the "
                                                f"plant holds the current over each period h, so a variation "
                                                f"faster than that is not simulated, got {self.current.period_s:g}")
        if self.actuators.model == "thrusters":
            veh = self.vehicle_params
            if not veh.thrusters:
                raise SpecError("actuators.model", f"'thrusters' needs a thruster table; vehicle {veh.name} has none")
            self.actuators.weight_vector(len(veh.thrusters))
        self.faults.check_steps(self.steps)
        if self.plant.vehicle_draw:
            try:
                self.plant_vehicle_params
            except SpecError as exc:
                raise SpecError("plant.vehicle_draw", exc.rule) from None

    @property
    def steps(self) -> int:
        return int(round(self.duration_s / self.controller.h))

    @property
    def vehicle_params(self) -> VehicleParams:
        """The vehicle the controller is designed for (and the plant, unless ``plant.vehicle_draw``)."""
        return vehicle_preset(self.vehicle)

    @property
    def plant_vehicle_params(self) -> VehicleParams:
        """The vehicle the plant simulates: the scenario's with ``plant.vehicle_draw`` applied."""
        from workbench.spec.uncertainty import apply_vehicle_draw
        return apply_vehicle_draw(self.vehicle_params, self.plant.vehicle_draw)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Scenario":
        return cls.from_mapping(data, "")
