"""The instrument's model plan: which contact model runs, and what it leaves out.

What ``lfa-sim explain --scene`` prints.
"""

from __future__ import annotations

import math

from ..instrument.assembly import Instrument
from ..physics import rate_state, stability, steady
from ..physics.parameters import Parameters
from ..trajectory.plan import inertia_time


def plan(contact: Parameters, normal_force: float, drive_speed: float, nominal: Instrument) -> dict:
    """Which contact model the instrument runs, and what it leaves out (for ``lfa-sim explain``).

    The integration issue's plan, extended: an ideal loop holds F_n, which is
    Eq. (26) (the reduced tier); a finite loop loads the contact through the
    leaf springs (the sprung tier).  The tangential inertia's time scale is
    compared with the sample period; it is kept either way, because the
    tick-loop stepper resolves it at about one step per sample.
    """
    dt = 1.0 / nominal.daq.sample_rate
    if rate_state.is_rate_state(contact.law):
        return _rate_state_plan(contact, normal_force, drive_speed, nominal, dt)
    z_ss = float(steady.steady_depth(contact, normal_force, max(drive_speed, 1e-12)))
    tau_ss = float(inertia_time(contact, z_ss))
    tau_min = float(inertia_time(contact, 5.0 * float(contact.z0)))
    stable = bool(stability.is_stable(contact, normal_force, max(drive_speed, 1e-12)))
    model = (
        "reduced (Eq. 26, F_n held exactly)"
        if nominal.loop.ideal
        else "sprung (Eq. 26 loaded through the springs)"
    )
    reasons = [
        "ideal loop: the piezo carries the normal inertia and holds F_n, the paper's reduced system"
        if nominal.loop.ideal
        else "finite loop: the normal load is the normal springs' force, set by the piezo and the tip depth",
        f"tangential inertia time {tau_ss:.2g} s at the steady depth and about {tau_min:.2g} s at the "
        f"shallowest depth of a slip, against the {dt:.2g} s sample period: kept (the tick-loop stepper "
        "resolves it at about one step per sample, so dropping it would save nothing)",
        "steady sliding is " + ("linearly stable" if stable else "unstable: stick-slip expected"),
    ]
    v = max(drive_speed, 1e-300)
    dropped = {
        "normal inertia of the tip": 0.0,
        "exact Bingham stick (arctan, v_c)": (4 / math.pi**2) * contact.crossover_speed / v
        if stable
        else None,
        "ringing of the unit out of contact": None,
    }
    if nominal.piezo.creep == 0.0 and nominal.piezo.hysteresis == 0.0:
        reasons.append("piezo creep and hysteresis: off (the scene does not ask for them)")
    return {
        "model": model,
        "tier": "reduced" if nominal.loop.ideal else "sprung",
        "sample_period_s": dt,
        "inertia_time_steady_s": tau_ss,
        "inertia_time_shallowest_s": tau_min,
        "reasons": reasons,
        "dropped": dropped,
    }


def _rate_state_plan(contact, normal_force, drive_speed, nominal, dt) -> dict:
    """The plan for a classical rate-and-state contact: quasistatic under the springs."""
    v = max(drive_speed, contact.v_ref)
    # the speed relaxes on m / (F_n dmu/dv) = m v / (F_n a)
    tau = contact.m * v / (normal_force * contact.a)
    k = nominal.springs.k_l
    kc = rate_state.critical_stiffness(contact, normal_force)
    ideal = nominal.loop.ideal
    reasons = [
        f"a classical rate-and-state contact ({contact.law} law): rigid normally, its state "
        "variables evolving with the slip",
        f"tangential inertia time m v / (F_n a) = {tau:.2g} s at {v:.3g} m/s, against the {dt:.2g} s "
        "sample period: dropped (the tip's force balance F_l = mu F_n gives its speed)",
        "ideal loop: F_n held exactly" if ideal else "finite loop: F_n and F_l are the springs' forces",
        f"spring-slider stiffness k_l = {k:.4g} N/m against k_c = {kc:.4g} N/m: steady sliding is "
        + ("stable" if k > kc else "unstable: stick-slip or runaway"),
    ]
    return {
        "model": "rate-and-state, quasistatic" + (" (F_n held exactly)" if ideal else " (under the springs)"),
        "tier": "rate-state quasistatic" if ideal else "rate-state sprung",
        "sample_period_s": dt,
        "inertia_time_steady_s": tau,
        "inertia_time_shallowest_s": tau,
        "reasons": reasons,
        # inertia lags the speed by tau; the friction's state changes on D_c / v
        "dropped": {
            "tangential inertia": tau * v / min(contact.d_c, contact.d_c2),
            "normal compliance of the contact": None,
        },
    }


__all__ = ["plan"]
