"""The plan of a trajectory: the cheapest tier whose dropped effects stay under the error
target, and what steady sliding tells the run (its start, its error scales).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..physics import material, stability, steady
from ..physics.contact import friction_area
from ..physics.parameters import RATE_STATE_LAWS, Parameters

MODELS = ("auto", "full", "reduced", "quasistatic")


@dataclass
class Plan:
    """The tier chosen for a scene, and the estimated error of each effect dropped."""

    model: str
    law: str
    error_target: float
    dropped: dict = field(default_factory=dict)  # effect -> estimated relative error
    reasons: list = field(default_factory=list)
    stable: bool = True  # steady sliding linearly stable at the operating point
    slow_eigenvalue: complex | None = None  # 1/s: of steady sliding, the one with the largest real part


def inertia_time(p: Parameters, depth):
    """Relaxation time of the sliding speed, ``m L / (eta (A_rx + c A_rz))`` (s)."""
    return p.m * p.L / (p.eta * friction_area(np.maximum(depth, 1e-300), p.R, p.c))


@dataclass(frozen=True)
class _Facts:
    """What the plan, the start and the error scales need from steady sliding."""

    depth: float  # m
    spring_extension: float  # m
    slow_eigenvalue: complex  # 1/s, the one with the largest real part
    stable: bool


def _facts(p: Parameters, normal_force, drive_speed) -> _Facts:
    st = steady.steady_state(p, normal_force, drive_speed)
    J = stability.steady_jacobian(p, normal_force, drive_speed)
    lam = np.linalg.eigvals(J)
    slow = complex(lam[np.argmax(lam.real)])
    return _Facts(
        depth=float(st.penetration_depth),
        spring_extension=float(st.spring_extension),
        slow_eigenvalue=slow,
        stable=bool(stability.margin_of(J) > 0.0),
    )


def plan(
    p: Parameters,
    normal_force,
    drive_speed,
    duration,
    error_target=1e-4,
    model="auto",
    sample_rate=10e3,
    facts: _Facts | None = None,
) -> Plan:
    """Pick the cheapest tier whose neglected effects stay below ``error_target``.

    Estimates (relative errors of the output on the sample grid):

    * **normal inertia** (full -> reduced): the feedback loop carries it; the
      paper's Eq. (26) is the reduced tier, so it is never an error against
      the paper's model (0).
    * **tangential inertia** (reduced -> quasistatic): the speed relaxes on
      ``tau = m L / (eta A)``; with ``A`` at the shallowest depth that occurs,
      the quasistatic tier lags by ``tau`` in every fast phase.  Steady
      sliding (linearly stable): the error is ``tau |lambda_slow|`` of the
      transient.  Stick-slip: not estimated a priori (``None``); the slip
      phases decide it, and :func:`simulate` measures it on the run.
    * **regularisation** (arctan -> exact Bingham): ``v_c`` against the
      slowest speed, ``(4/pi^2) v_c / v_min``.
    """
    exact = p.law  # the quasistatic tier runs the contact's law; the others its smooth form
    if exact in RATE_STATE_LAWS:
        raise ParameterError(
            "contact.law", exact,
            "a film law (bingham, arctan): simulate and explain solve Eq. (26); a rate-and-state "
            "contact runs in `lfa-sim velocity-step`, `steady`, `stability-boundary`, and on the "
            "instrument (`run`, `serve`)",
        )  # fmt: skip
    fa = facts if facts is not None else _facts(p, normal_force, drive_speed)
    smooth = material.law(exact).smooth
    pl = Plan(model=model, law=smooth, error_target=error_target, stable=fa.stable,
              slow_eigenvalue=fa.slow_eigenvalue)  # fmt: skip
    lam0 = fa.slow_eigenvalue
    if fa.stable:
        tau = float(inertia_time(p, fa.depth))
        inertia = min(1.0, tau * abs(lam0))
        v_min = drive_speed
        pl.reasons.append(f"steady sliding is linearly stable: the transient decays at {-lam0.real:.3g} 1/s")
    else:
        # Stick-slip: how much the inertia shifts each slip is not known before
        # the run; ``simulate`` measures it against a reduced run (None here).
        inertia = None
        v_min = 0.0
        if lam0.imag != 0.0:
            period = 2 * math.pi / abs(lam0.imag)
            pl.reasons.append(
                f"steady sliding is unstable: it grows at {lam0.real:.3g} 1/s with a period near "
                f"{period:.3g} s (stick-slip expected)"
            )
        else:
            pl.reasons.append(
                f"steady sliding is unstable: it diverges at {lam0.real:.3g} 1/s without oscillating "
                "(a relaxation oscillation expected)"
            )
    # None: the slowest speed of a stick-slip cycle is not known before the run
    regular = (4 / math.pi**2) * p.crossover_speed / v_min if v_min > 0 else None
    if model == "auto":
        if inertia is not None and inertia <= error_target:
            pl.model = "quasistatic"
            pl.law = exact
            pl.dropped = {"normal inertia": 0.0, "tangential inertia": inertia}
            if exact != smooth:
                pl.dropped[f"regularisation (exact {exact.capitalize()} used)"] = 0.0
        else:
            pl.model = "reduced"
            pl.dropped = {"normal inertia": 0.0}
            if inertia is not None:
                pl.reasons.append(f"tangential inertia would cost ~{inertia:.2g} > target {error_target:g}")
    else:
        pl.law = exact if model == "quasistatic" else smooth
        if model == "quasistatic":
            pl.dropped = {"normal inertia": 0.0, "tangential inertia": inertia}
        elif model == "reduced":
            pl.dropped = {"normal inertia": 0.0}
    if pl.law != exact:
        pl.dropped[regularisation_key(exact, pl.law)] = regular
    return pl


def regularisation_key(exact: str, smooth: str) -> str:
    """The name of the dropped effect when a tier runs ``smooth`` in place of ``exact``."""
    return f"exact {exact.capitalize()} stick ({smooth}, v_c)"


def state_scales(p: Parameters, normal_force, drive_speed, facts: _Facts | None = None) -> dict:
    """Typical sizes of the state variables, from steady sliding, for error control.

    ``x1``: spring extension (m), ``v``: speed (m/s), ``z``: depth (m).
    """
    fa = facts if facts is not None else _facts(p, normal_force, drive_speed)
    return {
        "x1": max(abs(fa.spring_extension), 1e-12),
        "v": drive_speed,
        "z": max(fa.depth, float(p.z0)),
    }


def initial_state(
    p: Parameters, normal_force, drive_speed, start="steady", perturbation=0.01, facts: _Facts | None = None
):
    """``(x1, x2, z, z_dot)``: steady sliding with the spring stretched by ``perturbation``,
    or ``start="rest"``: spring relaxed, tip at rest at the steady depth."""
    fa = facts if facts is not None else _facts(p, normal_force, drive_speed)
    z = fa.depth
    if start == "steady":
        return np.array([fa.spring_extension * (1 + perturbation), 0.0, z, 0.0])
    if start == "rest":
        return np.array([0.0, -drive_speed, z, 0.0])
    raise ParameterError("start", start, "'steady' or 'rest'")


__all__ = ["MODELS", "Plan", "plan", "inertia_time", "state_scales", "initial_state", "regularisation_key"]
