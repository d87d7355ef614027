"""The instrument's model plan: which contact model runs, and what it leaves out.

What ``lfa-sim explain --scene`` prints.
"""

from __future__ import annotations

import math

from ..instrument.assembly import Instrument
from ..physics import stability, steady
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


__all__ = ["plan"]
