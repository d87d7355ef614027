"""The compiled tick loop: every sample period, every component, in order.

1. the feedback controller (or, before landing, the approach ramp) on the
   *measured* normal force of the last sample;
2. the piezo, one exact zero-order-hold step towards the command;
3. the stage: after landing and the start delay ``t0`` it accelerates to
   the drive speed;
4. the contact (the sprung tier: Eq. 26 with the normal load applied through
   the leaf springs, whose base the piezo moves), integrated over the period
   by ROS2, with ``oversampling`` analog points inside it;
5. the heads (S-curves with the *true* constants), the anti-alias filters,
   the noise and the ADC;
6. the calibrated channels, computed with the *nominal* constants, as the
   real instrument computes them.

The arrays travel in three named tuples (:data:`State`, :data:`Settings`,
:data:`Work`) and every slot is read by its name (:mod:`.layout` and the
components' modules).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit, types
from numba.extending import overload

from ..instrument.controller import LOOP_GAIN, LOOP_HIGH, LOOP_SETPOINT, pi_bumpless, pi_step
from ..instrument.daq import (
    DQ_BITS,
    DQ_DT,
    DQ_OVERSAMPLING,
    DQ_RANGE,
    F_LATERAL,
    F_NORMAL,
    F_PIEZO,
    adc,
    biquad,
)
from ..instrument.heads import (
    HEAD_OFFSET,
    HEAD_PEAK,
    HEAD_S,
    HV_NOMINAL_LATERAL,
    HV_NOMINAL_NORMAL,
    HV_TRUE_LATERAL,
    HV_TRUE_NORMAL,
    N_NS,
    N_NZ,
    NEAR_PEAK,
    inverse_scurve_and_slope,
    noise_sample,
    scurve_and_slope,
)
from ..instrument.piezo import piezo_step
from ..instrument.springs import K_LL, K_LN, K_NL, K_NN
from ..instrument.stage import (
    S_COMMAND,
    S_POSITION,
    STAGE_ACCELERATION,
    STAGE_START_DELAY,
    STAGE_TRAVEL,
    stage_step,
)
from ..numerics import ros2
from ..numerics.kernels import REDUCED, RS_QUASISTATIC, RS_SPRUNG
from ..numerics.sprung_ros2 import WC_AGE, sprung_ros2
from ..numerics.toolbox import OK, STEP_TOO_SMALL
from ..physics.parameters import I_FN, I_KL, I_KLL, I_KLN, I_KNL, I_KNN, I_TA, I_U0, I_UDOT, I_VS
from .layout import (
    APPROACH,
    CH_DEPTH,
    CH_FLAGS,
    CH_LATERAL_FORCE,
    CH_LATERAL_HEAD,
    CH_NORMAL_FORCE,
    CH_NORMAL_HEAD,
    CH_PIEZO_EXTENSION,
    CH_PIEZO_MONITOR,
    CH_STAGE_POSITION,
    CH_TRUE_DEPTH,
    CH_TRUE_LATERAL_FORCE,
    CH_TRUE_NORMAL_FORCE,
    E_CMD,
    E_DL,
    E_DN,
    E_EREF,
    E_EXT,
    E_FNMEAS,
    E_H,
    E_RSL,
    E_RSN,
    E_T,
    E_TPHASE,
    E_VL,
    E_VN,
    FLAG_ADC_LATERAL,
    FLAG_ADC_NORMAL,
    FLAG_LOOP_SATURATED,
    FLAG_NO_CONTACT,
    FLAG_PEAK_LATERAL,
    FLAG_PEAK_NORMAL,
    FLAG_PIEZO_STOP,
    FLAG_STAGE_LIMIT,
    INCOMPLETE,
    LANDING_SEED,
    LOADED,
    MANUAL,
    MD_AUTOSTART,
    MD_CONTACT,
    MD_DISTURBED,
    MD_IDEAL,
    MD_PHASE,
    MD_RATE_STATE,
    MD_RIGID,
    MD_SAMPLES,
    MD_STATUS,
    PULL_OFF_DEPTH,
    RETRACT,
    SLIDING,
    ST_APPROACH_SPEED,
    ST_C_LL,
    ST_C_NL,
    ST_C_NN,
    ST_MONITOR,
    ST_RETRACTED,
    ST_RTOL,
    ST_SURFACE,
    ST_THETA1,
    ST_THETA2,
)

#: what changes from sample to sample: the contact's state, the engine's, each component's
State = namedtuple("State", "y es md pz ctl stg filt")
#: what a run is set up with: the kernel vector, each component's packed settings, the engine's
Settings = namedtuple("Settings", "k hv kn dq pv cp sp st atol")
#: scratch arrays and counters: the stepper's caches, the contact's analog points of one period
#: (``t_sub``, ``y_sub``) and the heads' (``sub``: deflections dx, dz and the extension, by row;
#: then each point's time after the period's start and its fraction of the period)
#: ``dist``: volts added at the lateral (row 0) and normal (row 1) ADC inputs, sample by sample,
#: while ``md[MD_DISTURBED]`` is 1 (an injected fault: pickup, a noise burst, an offset)
Work = namedtuple("Work", "stats wc t_sub y_sub sub f0 f1 k1 k2 u ynew ft J M piv jstate dist")
#: the heads' noise: the seeded generator, each head's settings, state and 1/f rows (0 lateral,
#: 1 normal; see :func:`~lfa_sim.instrument.heads.pack_noise`), drawn inside the loop
Noise = namedtuple("Noise", "rng nz ns rows")


def quiet_noise() -> Noise:
    """No noise (every level 0: the loop draws nothing), for maps that must be deterministic."""
    return Noise(np.random.default_rng(0), np.zeros((2, N_NZ)), np.zeros((2, N_NS)), np.zeros((2, 1)))


EXP_MINUS_HALF = math.exp(-0.5)  # the S-curve's peak is S w e^-1/2


#: the stepper's choice by type (:func:`_contact_step`, :func:`_fresh_jacobian`) is compiled as a
#: function of its own, which LLVM inlines (no call to it is left in the loop's code): numba's
#: own inlining of an overload into the loop cost about 0.5 s of its first compile (medians of
#: eight compiles, about 6%), for results the same to the bit and a loop no faster
_OVERLOAD_OPTIONS = {"nogil": True, "error_model": "numpy", "_nrt": False}


def _contact_step(
    wc, tier, y, t, dt, t_sub, y_sub, k, rtol, atol, h, u_end, stats,
    f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate,
):  # fmt: skip
    """The contact over one period ``(t, t + dt]``, with its analog points ``t_sub`` into
    ``y_sub``: ``(status, h, points done)``; ``u_end``, the piezo position the next period
    starts from (see :func:`~lfa_sim.numerics.sprung_ros2.sprung_ros2`).  ``wc`` None: the
    generic ROS2 on ``tier`` (the ideal loop's reduced tier, any rate-and-state contact);
    otherwise the scalar ROS2 of the sprung tier, ``wc`` its Jacobian cache.  Chosen by type
    when the tick loop is compiled, so that each compiles one stepper only: the sprung tier's
    loop never builds the generic one's array kernels for every tier (nor the other way
    round), which halves the first compile of ``lfa-sim serve`` on a ploughing scene."""
    raise NotImplementedError("compiled only: called from the tick loop")


@overload(_contact_step, jit_options=_OVERLOAD_OPTIONS)
def _contact_step_typed(
    wc, tier, y, t, dt, t_sub, y_sub, k, rtol, atol, h, u_end, stats,
    f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate,
):  # fmt: skip
    if isinstance(wc, types.NoneType):

        def generic(
            wc, tier, y, t, dt, t_sub, y_sub, k, rtol, atol, h, u_end, stats,
            f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate,
        ):  # fmt: skip
            return _generic_period(
                tier, y, t, dt, t_sub, y_sub, k, rtol, atol, h, stats,
                f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate,
            )  # fmt: skip

        return generic

    def sprung(
        wc, tier, y, t, dt, t_sub, y_sub, k, rtol, atol, h, u_end, stats,
        f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate,
    ):  # fmt: skip
        return _sprung_period(y, t, dt, t_sub, y_sub, k, rtol, atol, h, u_end, stats, wc)

    return sprung


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def _generic_period(
    tier, y, t, dt, t_sub, y_sub, k, rtol, atol, h, stats, f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate
):
    """The generic ROS2 on ``tier`` over one period: ``(status, h, points done)``; compiled
    apart and without reference counts, as :func:`_sprung_period`."""
    status, h, ko, _ = ros2.ros2_integrate(
        tier, y, t, t + dt, t_sub, 0, y_sub, k, rtol, atol, 3, h, dt, 1000000,
        stats, f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate,
    )  # fmt: skip
    return status, h, ko


@njit(nogil=True, error_model="numpy", _nrt=False)
def _sprung_period(y, t, dt, t_sub, y_sub, k, rtol, atol, h, u_end, stats, wc):
    """The sprung tier's ROS2 over one period: ``(status, h, points done)``.  Compiled apart
    from the tick loop (inlined, it doubles the loop's first compile) and without reference
    counts (a count per array argument and call costs more than the step's arithmetic); not
    cached itself, as :func:`~lfa_sim.numerics.sprung_ros2.sprung_ros2`: the loop is.
    Without the work and dissipation quadratures: nothing the loop computes reads them."""
    status, h, ko, _ = sprung_ros2(
        y, t, t + dt, t_sub, y_sub, k, rtol, atol, h, dt, 1000000, stats, wc, u_end, False
    )
    return status, h, ko


def _fresh_jacobian(wc, jstate):
    """Mark the stepper's Jacobian stale (a landing): ``wc``'s if given, else ``jstate``'s."""
    raise NotImplementedError("compiled only: called from the tick loop")


@overload(_fresh_jacobian, jit_options=_OVERLOAD_OPTIONS)
def _fresh_jacobian_typed(wc, jstate):
    if isinstance(wc, types.NoneType):

        def generic(wc, jstate):
            jstate[ros2.J_AGE] = 1e9

        return generic

    def sprung(wc, jstate):
        wc[WC_AGE] = 1e9

    return sprung


@njit(nogil=True, error_model="numpy", inline="always")
def contact_tier(md):
    """The tier the generic ROS2 runs for modes ``md``: a rate-and-state contact's (with the
    ideal loop without inertia), else the reduced tier (the ideal loop's ploughing contact)."""
    if md[MD_RATE_STATE] == 1:
        return RS_QUASISTATIC if md[MD_IDEAL] == 1 else RS_SPRUNG
    return REDUCED


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def ticks(
    n,
    y, es, md, pz, ctl, stg, filt,  # State
    k, hv, kn, dq, pv, cp, sp, st, atol,  # Settings
    stats, wc, t_sub, y_sub, sub, f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate, dist,  # Work
    rng, nz, ns, rows,  # Noise
    out,
):  # fmt: skip
    """Advance ``n`` sample periods; fill ``out[i, :]`` for samples 1..n of the block.

    The arguments are the fields of :data:`State`, :data:`Settings`, :data:`Work` and
    :data:`Noise` in their order (:func:`advance` passes them; separate arrays compile to a
    faster loop than tuples of them; for ``rng``, the generator's ``bit_generator``), then
    ``out``.  Returns the number of samples done (``n``
    unless the contact integration failed: then ``md[MD_STATUS]`` says why).

    The heads' noise is drawn here, at the start of each period, from the generator itself:
    the period is one chain of dependent steps (the loop's command, the piezo, the contact,
    the heads, the filters, the ADC, the inversion, the next command), and the draws, which
    depend on none of it, run in the chain's idle time (fig6: 19-29 ns per period against
    61-66 ns for the same draws made by numpy before the block).

    Compiled without numba's reference counts (``_nrt=False``): the loop allocates nothing,
    and every array it hands to a kernel was counted in and out again, an atomic operation
    each, about 23 per tick, which cost more than the heads and the loop together (fig6: 440
    against 300 ns per tick).
    """
    dt = dq[DQ_DT]
    inv_dt = 1.0 / dt
    q = int(dq[DQ_OVERSAMPLING])
    bits = dq[DQ_BITS]
    vrange = dq[DQ_RANGE]
    setpoint = cp[LOOP_SETPOINT]
    ideal = md[MD_IDEAL] == 1
    rigid = md[MD_RIGID] == 1
    # a classical rate-and-state contact: no indentation and no inertia (its inertia time is
    # microseconds), its state variables in y[1], y[2], on the generic ROS2
    rsf = md[MD_RATE_STATE] == 1
    disturbed = md[MD_DISTURBED] == 1
    # the generic ROS2 runs the ideal loop's reduced tier and any rate-and-state contact (the
    # engine passes ``wc`` None), the scalar one the sprung tier (``wc`` its Jacobian cache):
    # see _contact_step
    generic_tier = contact_tier(md)
    surface = st[ST_SURFACE]
    rtol = st[ST_RTOL]
    pmon = st[ST_MONITOR]
    # the analog points of one period
    sub_dx = sub[0]
    sub_dz = sub[1]
    sub_e = sub[2]
    # the analog points' times after the period's start and their fractions of it, the same
    # for every period: divided out once a block instead of twice a point every period
    sub_dt = sub[3]
    sub_th = sub[4]
    for j in range(q):
        sub_dt[j] = (j + 1) * dt / q
        sub_th[j] = (j + 1.0) / q
    if ideal:
        k[I_FN] = setpoint  # the reduced tier holds the loop's setpoint
    # the true heads make the signals, the nominal ones read them
    s_l, w_l = hv[HV_TRUE_LATERAL + HEAD_S], hv[HV_TRUE_LATERAL + HEAD_PEAK]
    off_l = hv[HV_TRUE_LATERAL + HEAD_OFFSET]
    s_n, w_n = hv[HV_TRUE_NORMAL + HEAD_S], hv[HV_TRUE_NORMAL + HEAD_PEAK]
    off_n = hv[HV_TRUE_NORMAL + HEAD_OFFSET]
    ns_l, nw_l = hv[HV_NOMINAL_LATERAL + HEAD_S], hv[HV_NOMINAL_LATERAL + HEAD_PEAK]
    noff_l = hv[HV_NOMINAL_LATERAL + HEAD_OFFSET]
    ns_n, nw_n = hv[HV_NOMINAL_NORMAL + HEAD_S], hv[HV_NOMINAL_NORMAL + HEAD_PEAK]
    noff_n = hv[HV_NOMINAL_NORMAL + HEAD_OFFSET]
    vpk_l = ns_l * nw_l * EXP_MINUS_HALF
    vpk_n = ns_n * nw_n * EXP_MINUS_HALF
    for i in range(n):
        noise_l = noise_sample(rng, nz, ns, rows, 0)
        noise_n = noise_sample(rng, nz, ns, rows, 1)
        t = es[E_T]
        phase = md[MD_PHASE]
        flags = 0
        # 1. approach or feedback, on the last measured normal force
        e_old = es[E_EXT]
        if ideal:
            cmd = 0.0
        elif phase == MANUAL:
            cmd = es[E_CMD]  # the piezo is driven directly (calibration); the stage runs as told
        elif phase == RETRACT:
            cmd = max(es[E_CMD] - st[ST_APPROACH_SPEED] * dt, st[ST_RETRACTED])  # back up
        elif phase == APPROACH:
            cmd = min(es[E_CMD] + st[ST_APPROACH_SPEED] * dt, cp[LOOP_HIGH])
            if es[E_FNMEAS] >= setpoint:
                pi_bumpless(ctl, setpoint - es[E_FNMEAS], es[E_CMD], cp[LOOP_GAIN])
                phase = LOADED
                es[E_TPHASE] = t
                cmd = es[E_CMD]
        else:
            cmd, limited = pi_step(ctl, setpoint - es[E_FNMEAS], cp, dt)
            if limited:
                flags |= FLAG_LOOP_SATURATED
        es[E_CMD] = cmd
        # 2. piezo
        if ideal:
            e_new = e_old
            stop = False
        else:
            e_new, stop = piezo_step(pz, cmd, pv)
        if stop:
            flags |= FLAG_PIEZO_STOP
        # 3. stage
        if phase == LOADED and md[MD_AUTOSTART] == 1 and t - es[E_TPHASE] >= sp[STAGE_START_DELAY]:
            phase = SLIDING
        target = stg[S_COMMAND] if phase == SLIDING or phase == MANUAL else 0.0
        v_old = k[I_VS]
        v_mean, at_limit = stage_step(stg, target, sp[STAGE_ACCELERATION], dt, sp[STAGE_TRAVEL])
        if at_limit:
            flags |= FLAG_STAGE_LIMIT
        # 4. contact
        u0 = e_old - surface
        u1 = e_new - surface
        k[I_U0] = u0
        k[I_UDOT] = (u1 - u0) * inv_dt
        k[I_TA] = t
        k[I_VS] = v_mean
        for j in range(q):
            t_sub[j] = t + sub_dt[j]
        contact = md[MD_CONTACT] == 1
        if rigid:
            # a rigid reference sample with a lateral stop at stage position 0: no
            # contact dynamics; pressed when u > 0, otherwise free normally (F_n = 0)
            contact = u1 > 0.0
        elif not contact and (ideal or u1 > 0.0):
            contact = True  # lands: starts indenting from the surface, at rest
            y[0] = 0.0
            y[1] = -v_mean
            if rsf:
                y[1] = st[ST_THETA1]  # a fresh rate-and-state contact: its initial state
                y[2] = st[ST_THETA2]
            else:
                y[2] = LANDING_SEED
            es[E_H] = min(es[E_H], 1e-7)
            _fresh_jacobian(wc, jstate)
        elif contact and rsf and not ideal and u1 <= 0.0:
            contact = False  # lifted off the rigid surface of a rate-and-state contact
        elif contact and not rsf:
            y[1] += v_old - v_mean  # the tip's speed is continuous across a change of stage speed
        if rsf and contact and u0 < 0.0:
            # lands within this period: the rigid surface presses from the touch on
            k[I_U0] = 0.0
            k[I_UDOT] = u1 / dt
        if contact and not rigid:
            status, h, ko = _contact_step(
                wc, generic_tier, y, t, dt, t_sub, y_sub, k, rtol, atol, es[E_H], u1, stats,
                f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate,
            )  # fmt: skip
            es[E_H] = h
            if status == STEP_TOO_SMALL and not ideal and not rsf and y[2] < PULL_OFF_DEPTH:
                # pulled off: the 1/z terms of Eq. (26) make the last nanometres singular;
                # the tip leaves the surface here (what is left of the sub-samples is at it)
                y[2] = 0.0
                for j in range(ko, q):
                    y_sub[j, 0] = y[0]
                    y_sub[j, 1] = y[1]
                    y_sub[j, 2] = 0.0
                status = OK
                ko = q
                es[E_H] = 1e-7
            if status != OK or ko != q:
                md[MD_STATUS] = status if status != OK else INCOMPLETE
                return i
            if y[2] <= 0.0 and not ideal and not rsf:
                contact = False  # pulled off: the depth reached the surface
        md[MD_CONTACT] = 1 if contact else 0
        if not contact:
            flags |= FLAG_NO_CONTACT
        x_b = stg[S_POSITION]
        # 5. heads through the anti-alias filters (true constants), at the analog points
        vl = 0.0
        vn = 0.0
        vp = 0.0
        dzl = 0.0
        dxl = 0.0
        z_last = 0.0
        e_last = e_new
        for j in range(q):
            th = sub_th[j]
            e_j = e_old + th * (e_new - e_old)
            if rigid:
                dx = x_b - (1.0 - th) * v_mean * dt  # the stage against the stop
                if e_j - surface > 0.0:
                    dz = e_j - surface
                else:
                    dz = st[ST_C_NL] * dx / st[ST_C_LL]  # F_n = 0: dz = c_nl F_l, F_l = dx / c_l
                z = 0.0
            elif contact:
                x1 = y_sub[j, 0]
                z = 0.0 if rsf else y_sub[j, 2]
                if ideal:
                    fl = -k[I_KL] * x1
                    dz = st[ST_C_NN] * setpoint + st[ST_C_NL] * fl  # compliance rows of Eq. (18)
                    e_j = surface + z + dz
                    dx = -x1
                else:
                    dz = e_j - surface - z
                    dx = -x1
            else:
                z = min(e_j - surface, 0.0)
                dz = 0.0
                dx = 0.0
            sub_dx[j] = dx + off_l
            sub_dz[j] = dz + off_n
            sub_e[j] = e_j
            dzl = dz
            dxl = dx
            z_last = z
            e_last = e_j
        # the S-curves at the period's end, and to first order about it inside the
        # period (the deflection moves at most a fraction of a um in 100 us: the
        # second-order term is below 1e-3 of that, far below the noise)
        vl_end, sl = scurve_and_slope(sub_dx[q - 1], s_l, w_l)
        vn_end, sn = scurve_and_slope(sub_dz[q - 1], s_n, w_n)
        for j in range(q):
            vl = biquad(vl_end + sl * (sub_dx[j] - sub_dx[q - 1]), dq, filt, F_LATERAL)
            vn = biquad(vn_end + sn * (sub_dz[j] - sub_dz[q - 1]), dq, filt, F_NORMAL)
            vp = biquad(sub_e[j] * pmon, dq, filt, F_PIEZO)
        if ideal:
            es[E_EXT] = e_last
        else:
            es[E_EXT] = e_new
        # an injected disturbance at the ADC inputs (V), then the noise (m, converted at the
        # head's slope) and the ADC
        if disturbed:
            vl += dist[0, i]
            vn += dist[1, i]
        vl, over_l = adc(vl + s_l * noise_l, bits, vrange)
        vn, over_n = adc(vn + s_n * noise_n, bits, vrange)
        vp, _ = adc(vp, bits, vrange)
        if over_l:
            flags |= FLAG_ADC_LATERAL
        if over_n:
            flags |= FLAG_ADC_NORMAL
        # near the peak, from the voltage; past it, from the head's sum signal (the light it
        # gets back falls once the mirror is beyond the peak), which the voltage alone cannot say
        if abs(vl) >= NEAR_PEAK * vpk_l or abs(sub_dx[q - 1]) > w_l:
            flags |= FLAG_PEAK_LATERAL
        if abs(vn) >= NEAR_PEAK * vpk_n or abs(sub_dz[q - 1]) > w_n:
            flags |= FLAG_PEAK_NORMAL
        # 6. calibrated channels (nominal constants)
        # each from a Newton step ahead of the last sample's deflection, which costs no
        # exponential: one iteration then finishes it (see inverse_scurve_and_slope)
        g_l = es[E_DL] + noff_l + (vl - es[E_VL]) * es[E_RSL]
        g_n = es[E_DN] + noff_n + (vn - es[E_VN]) * es[E_RSN]
        d_l, sl_nom = inverse_scurve_and_slope(vl, ns_l, nw_l, g_l)
        d_n, sn_nom = inverse_scurve_and_slope(vn, ns_n, nw_n, g_n)
        d_l -= noff_l
        d_n -= noff_n
        es[E_DL] = d_l
        es[E_DN] = d_n
        es[E_VL] = vl
        es[E_VN] = vn
        es[E_RSL] = 1.0 / sl_nom if sl_nom > 0.0 else 0.0
        es[E_RSN] = 1.0 / sn_nom if sn_nom > 0.0 else 0.0
        fn_meas = kn[K_NN] * d_n + kn[K_NL] * d_l
        fl_meas = kn[K_LN] * d_n + kn[K_LL] * d_l
        e_mon = vp / pmon
        es[E_FNMEAS] = fn_meas
        # truth
        if rigid:
            if contact:
                fn_true = k[I_KNN] * dzl + k[I_KNL] * dxl
                fl_true = k[I_KLN] * dzl + k[I_KLL] * dxl
            else:
                fn_true = 0.0
                fl_true = dxl / st[ST_C_LL]
        elif contact and not ideal:
            fn_true = k[I_KNN] * dzl + k[I_KNL] * dxl
            fl_true = k[I_KLN] * dzl + k[I_KLL] * dxl
        elif contact:
            fn_true = setpoint
            fl_true = k[I_KL] * dxl
        else:
            fn_true = 0.0
            fl_true = 0.0
        out[i, CH_LATERAL_HEAD] = vl
        out[i, CH_NORMAL_HEAD] = vn
        out[i, CH_PIEZO_MONITOR] = vp
        out[i, CH_LATERAL_FORCE] = fl_meas
        out[i, CH_NORMAL_FORCE] = fn_meas
        out[i, CH_DEPTH] = e_mon - es[E_EREF] - d_n
        out[i, CH_PIEZO_EXTENSION] = e_last
        out[i, CH_STAGE_POSITION] = stg[S_POSITION]
        out[i, CH_TRUE_LATERAL_FORCE] = fl_true
        out[i, CH_TRUE_NORMAL_FORCE] = fn_true
        out[i, CH_TRUE_DEPTH] = z_last
        out[i, CH_FLAGS] = flags
        es[E_T] = t + dt
        md[MD_PHASE] = phase
        md[MD_SAMPLES] += 1
    return n


@njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
def replay_contact(
    rec, rec_y, rec_h, k, rtol, atol, dt, tier, y, stats,
    wc, t_sub, y_sub, f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate,
):  # fmt: skip
    """The tick loop's contact stepper alone over recorded periods (``bench realtime``'s
    breakdown): from state ``rec_y[0]`` and step ``rec_h[0]``, period ``i`` with the inputs
    ``rec[i] = (u0, u_dot, t, v_s)`` as the loop set them, each from where the last ended."""
    q = t_sub.size
    n = rec.shape[0]
    for j in range(y.size):
        y[j] = rec_y[0, j]
    h = rec_h[0]
    for i in range(n):
        k[I_U0] = rec[i, 0]
        k[I_UDOT] = rec[i, 1]
        k[I_TA] = rec[i, 2]
        k[I_VS] = rec[i, 3]
        t = rec[i, 2]
        for j in range(q):
            t_sub[j] = t + (j + 1) * dt / q
        u_end = rec[i + 1, 0] if i + 1 < n else math.nan
        status, h, ko = _contact_step(
            wc, tier, y, t, dt, t_sub, y_sub, k, rtol, atol, h, u_end, stats,
            f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate,
        )  # fmt: skip
        if status != OK:
            return i
    return n


def advance(n, s: State, c: Settings, w: Work, noise: Noise, out) -> int:
    """:func:`ticks` on the named tuples: ``n`` samples into ``out``; the samples done.  The
    loop is handed the noise generator's bit generator: numba unboxes the generator itself
    with a reference count, which a loop compiled without them never gives back (about 50
    bytes a call), and the loop entered through a function with them compiled about 0.65 s
    longer (medians of six compiles: that function made the loop's machine code a second time)."""
    return ticks(n, *s, *c, *w, noise.rng.bit_generator, *noise[1:], out)


__all__ = ["ticks", "advance", "quiet_noise", "State", "Settings", "Work", "Noise"]
