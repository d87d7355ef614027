"""The engine: the instrument's tick loop, composing the contact and the instrument.

Every sample period (100 us at 10 kHz) it runs, in this order and compiled:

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

With an ideal loop the contact runs the reduced tier (F_n held exactly) and
the piezo follows it without dynamics: that is the paper's Eq. (26).

Out of contact the tip hangs at rest from the unit (no deflection, no
ringing: the unit's own lateral oscillation is not modelled); it lands when
the piezo brings it to the surface.  A block is a dict of numpy arrays, one
per channel, with its first sample's time and a sequence number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .errors import ParameterError, SolverError
from .instrument.controller import C_SATURATED, N_CONTROLLER, FeedbackLoop, pi_bumpless, pi_step
from .instrument.daq import Acquisition, adc, biquad, biquad_settle
from .instrument.heads import NEAR_PEAK, FocusErrorHead, HeadNoise, inverse_scurve, scurve_and_slope
from .instrument.piezo import N_PIEZO, Piezo, piezo_settle, piezo_step
from .instrument.springs import LeafSprings
from .instrument.stage import N_STAGE, Stage, stage_step
from .numerics import ros2
from .numerics.kernels import REDUCED, SPRUNG
from .numerics.rodas import OK, STATUS_TEXT, STEP_TOO_SMALL
from .numerics.sprung_ros2 import WC_AGE, sprung_ros2
from .numerics.sprung_ros2 import cache as sprung_cache
from .physics import material, steady
from .physics.parameters import (
    I_FN,
    I_KL,
    I_KLL,
    I_KLN,
    I_KNL,
    I_KNN,
    I_TA,
    I_U0,
    I_UDOT,
    I_VS,
    Parameters,
    kernel_vector,
)

# channels of a block, in order; units in CHANNEL_UNITS
CHANNELS = (
    "lateral_head",
    "normal_head",
    "piezo_monitor",
    "lateral_force",
    "normal_force",
    "depth",
    "piezo_extension",
    "stage_position",
    "true_lateral_force",
    "true_normal_force",
    "true_depth",
    "flags",
)
CHANNEL_UNITS = {
    "lateral_head": "V",
    "normal_head": "V",
    "piezo_monitor": "V",
    "lateral_force": "N",
    "normal_force": "N",
    "depth": "m",
    "piezo_extension": "m",
    "stage_position": "m",
    "true_lateral_force": "N",
    "true_normal_force": "N",
    "true_depth": "m",
    "flags": "1",
}
(CH_VL, CH_VN, CH_VP, CH_FL, CH_FN, CH_DEPTH, CH_E, CH_X, CH_TFL, CH_TFN, CH_TZ, CH_FLAGS) = range(12)
N_CH = len(CHANNELS)

# flag bits
FLAG_ADC_LATERAL = 1
FLAG_ADC_NORMAL = 2
FLAG_PEAK_LATERAL = 4
FLAG_PEAK_NORMAL = 8
FLAG_PIEZO_STOP = 16
FLAG_STAGE_LIMIT = 32
FLAG_LOOP_SATURATED = 64
FLAG_NO_CONTACT = 128
FLAG_NAMES = {
    FLAG_ADC_LATERAL: "lateral ADC over range",
    FLAG_ADC_NORMAL: "normal ADC over range",
    FLAG_PEAK_LATERAL: "lateral head at or past its peak",
    FLAG_PEAK_NORMAL: "normal head at or past its peak",
    FLAG_PIEZO_STOP: "piezo at an end stop",
    FLAG_STAGE_LIMIT: "stage at its travel limit",
    FLAG_LOOP_SATURATED: "feedback output limited",
    FLAG_NO_CONTACT: "tip out of contact",
}

# phases
APPROACH, LOADED, SLIDING, MANUAL, RETRACT = 0, 1, 2, 3, 4
PHASE_NAMES = {
    APPROACH: "approaching",
    LOADED: "in contact",
    SLIDING: "sliding",
    MANUAL: "manual piezo",
    RETRACT: "retracting",
}

# engine state slots
E_T, E_PHASE, E_CONTACT, E_H, E_TPHASE, E_FNMEAS, E_CMD = 0, 1, 2, 3, 4, 5, 6
E_EXT, E_EREF, E_STATUS, E_SAMPLES, E_REFSET = 7, 8, 9, 10, 11
E_DL, E_DN = 12, 13  # last measured deflections (m): the next inversion starts there
N_ENGINE = 14

#: the depth channel's zero: where the measured F_n first exceeds this fraction of the setpoint
CONTACT_DETECT = 0.02

EXP_MINUS_HALF = math.exp(-0.5)  # the S-curve's peak is S w e^-1/2

#: below this depth (m) a contact whose step size collapses is taken as pulled off
PULL_OFF_DEPTH = 1e-9

#: depth (m) from which a tip that reaches the surface starts indenting
LANDING_SEED = 1e-12


@dataclass(frozen=True)
class Instrument:
    """Everything around the contact, in SI units."""

    springs: LeafSprings = field(default_factory=LeafSprings)
    lateral_head: FocusErrorHead = field(default_factory=FocusErrorHead)
    normal_head: FocusErrorHead = field(default_factory=FocusErrorHead)
    daq: Acquisition = field(default_factory=Acquisition)
    piezo: Piezo = field(default_factory=Piezo)
    loop: FeedbackLoop = field(default_factory=FeedbackLoop)
    stage: Stage = field(default_factory=Stage)
    surface_at: float = 30e-6  # piezo extension where the unloaded tip touches the sample (m)
    approach_speed: float = 20e-6  # piezo extension speed while approaching (m/s)
    approach_start: float = 2e-6  # distance above the surface the approach starts from (m)


def _heads_vector(true: Instrument, nominal: Instrument) -> np.ndarray:
    out = []
    for inst in (true, nominal):
        for h in (inst.lateral_head, inst.normal_head):
            out += [h.sensitivity, h.peak, h.offset]
    return np.array(out)


@njit(cache=True, nogil=True, error_model="numpy")
def _ticks(
    n, y, es, pz, ctl, stg, filt, k, hv, kn, dq, pv, cp, sp, misc, noise_l, noise_n, out, stats,
    f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate, wc, atol, t_sub, y_sub,
):  # fmt: skip
    """Advance ``n`` sample periods; fill ``out[i, :]`` for samples 1..n of the block."""
    dt = dq[8]
    q = int(dq[7])
    bits = dq[5]
    vrange = dq[6]
    setpoint = cp[4]
    ideal = cp[5] > 0.5
    surface = misc[0]
    rtol = misc[3]
    pmon = misc[4]  # piezo monitor: volts per metre
    tier = REDUCED if ideal else SPRUNG
    sub_dx = np.empty(q)
    sub_dz = np.empty(q)
    sub_e = np.empty(q)
    for i in range(n):
        t = es[E_T]
        phase = int(es[E_PHASE])
        flags = 0
        # 1. approach or feedback, on the last measured normal force
        e_old = es[E_EXT]
        if ideal:
            cmd = 0.0
        elif phase == MANUAL:
            cmd = es[E_CMD]  # the piezo is driven directly (calibration); the stage runs as told
        elif phase == RETRACT:
            cmd = max(es[E_CMD] - misc[1] * dt, misc[10])  # back up at the approach speed
        elif phase == APPROACH:
            cmd = min(es[E_CMD] + misc[1] * dt, cp[3])
            if es[E_FNMEAS] >= setpoint:
                pi_bumpless(ctl, setpoint - es[E_FNMEAS], es[E_CMD], cp[0])
                phase = LOADED
                es[E_TPHASE] = t
                cmd = es[E_CMD]
        else:
            cmd = pi_step(ctl, setpoint - es[E_FNMEAS], cp[0], cp[1], dt, cp[2], cp[3])
            if ctl[C_SATURATED] > 0.5:
                flags |= 64
        es[E_CMD] = cmd
        # 2. piezo
        if ideal:
            e_new = e_old
            stop = False
        else:
            e_new, stop = piezo_step(pz, cmd, pv)
        if stop:
            flags |= 16
        # 3. stage
        if phase == LOADED and misc[9] > 0.5 and t - es[E_TPHASE] >= sp[2]:
            phase = SLIDING
        target = sp[0] if phase == SLIDING or phase == MANUAL else 0.0
        v_old = k[I_VS]
        v_mean, at_limit = stage_step(stg, target, sp[1], dt, sp[3])
        if at_limit:
            flags |= 32
        # 4. contact
        u0 = e_old - surface
        u1 = e_new - surface
        k[I_U0] = u0
        k[I_UDOT] = (u1 - u0) / dt
        k[I_TA] = t
        k[I_VS] = v_mean
        for j in range(q):
            t_sub[j] = t + (j + 1) * dt / q
        contact = es[E_CONTACT] > 0.5
        rigid = misc[7] > 0.5
        if rigid:
            # a rigid reference sample with a lateral stop at stage position 0: no
            # contact dynamics; pressed when u > 0, otherwise free normally (F_n = 0)
            contact = u1 > 0.0
        elif not contact and (ideal or u1 > 0.0):
            contact = True  # lands: starts indenting from the surface, at rest
            y[0] = 0.0
            y[1] = -v_mean
            y[2] = LANDING_SEED
            es[E_H] = min(es[E_H], 1e-7)
            jstate[0] = 1e9  # a fresh Jacobian
            wc[WC_AGE] = 1e9
        elif contact:
            y[1] += v_old - v_mean  # the tip's speed is continuous across a change of stage speed
        if contact and not rigid:
            if ideal:
                status, h, ko = ros2.ros2_integrate(
                    tier, y, t, t + dt, t_sub, 0, y_sub, k, rtol, atol, 3, es[E_H], dt, 1000000, stats,
                    f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate,
                )  # fmt: skip
            else:
                status, h, ko = sprung_ros2(
                    y, t, t + dt, t_sub, y_sub, k, rtol, atol, es[E_H], dt, 1000000, stats, wc
                )
            es[E_H] = h
            if status == STEP_TOO_SMALL and not ideal and y[2] < PULL_OFF_DEPTH:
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
                es[E_STATUS] = status if status != OK else 99
                return i
            if y[2] <= 0.0 and not ideal:
                contact = False  # pulled off: the depth reached the surface
        es[E_CONTACT] = 1.0 if contact else 0.0
        if not contact:
            flags |= 128
        x_b = stg[0]
        # 5. heads through the anti-alias filters (true constants), at the analog points
        vl = 0.0
        vn = 0.0
        vp = 0.0
        dzl = 0.0
        dxl = 0.0
        z_last = 0.0
        e_last = e_new
        for j in range(q):
            th = (j + 1.0) / q
            e_j = e_old + th * (e_new - e_old)
            if rigid:
                dx = x_b - (1.0 - th) * v_mean * dt  # the stage against the stop
                if e_j - surface > 0.0:
                    dz = e_j - surface
                else:
                    dz = misc[6] * dx / misc[8]  # F_n = 0: dz = c_nl F_l, F_l = dx / c_l
                z = 0.0
            elif contact:
                x1 = y_sub[j, 0]
                z = y_sub[j, 2]
                if ideal:
                    fl = -k[I_KL] * x1
                    dz = misc[5] * setpoint + misc[6] * fl  # compliance rows of Eq. (18)
                    e_j = surface + z + dz
                    dx = -x1
                else:
                    dz = e_j - surface - z
                    dx = -x1
            else:
                z = min(e_j - surface, 0.0)
                dz = 0.0
                dx = 0.0
            sub_dx[j] = dx + hv[2]
            sub_dz[j] = dz + hv[5]
            sub_e[j] = e_j
            dzl = dz
            dxl = dx
            z_last = z
            e_last = e_j
        # the S-curves at the period's end, and to first order about it inside the
        # period (the deflection moves at most a fraction of a um in 100 us: the
        # second-order term is below 1e-3 of that, far below the noise)
        vl_end, sl = scurve_and_slope(sub_dx[q - 1], hv[0], hv[1])
        vn_end, sn = scurve_and_slope(sub_dz[q - 1], hv[3], hv[4])
        for j in range(q):
            vl = biquad(vl_end + sl * (sub_dx[j] - sub_dx[q - 1]), dq, filt, 0)
            vn = biquad(vn_end + sn * (sub_dz[j] - sub_dz[q - 1]), dq, filt, 1)
            vp = biquad(sub_e[j] * pmon, dq, filt, 2)
        if ideal:
            es[E_EXT] = e_last
        else:
            es[E_EXT] = e_new
        # noise (m, converted at the head's slope) and the ADC
        vl, over_l = adc(vl + hv[0] * noise_l[i], bits, vrange)
        vn, over_n = adc(vn + hv[3] * noise_n[i], bits, vrange)
        vp, _ = adc(vp, bits, vrange)
        if over_l:
            flags |= 1
        if over_n:
            flags |= 2
        vpk_l = hv[6] * hv[7] * EXP_MINUS_HALF
        vpk_n = hv[9] * hv[10] * EXP_MINUS_HALF
        if abs(vl) >= NEAR_PEAK * vpk_l:
            flags |= 4
        if abs(vn) >= NEAR_PEAK * vpk_n:
            flags |= 8
        # 6. calibrated channels (nominal constants)
        d_l = inverse_scurve(vl, hv[6], hv[7], es[E_DL] + hv[8]) - hv[8]
        d_n = inverse_scurve(vn, hv[9], hv[10], es[E_DN] + hv[11]) - hv[11]
        es[E_DL] = d_l
        es[E_DN] = d_n
        fn_meas = kn[0] * d_n + kn[1] * d_l
        fl_meas = kn[2] * d_n + kn[3] * d_l
        e_mon = vp / pmon
        es[E_FNMEAS] = fn_meas
        if es[E_REFSET] < 0.5 and fn_meas > misc[2] * setpoint:
            # first contact, as the instrument sees it: the depth channel's zero
            es[E_EREF] = e_mon - d_n
            es[E_REFSET] = 1.0
        # truth
        if rigid:
            if contact:
                fn_true = k[I_KNN] * dzl + k[I_KNL] * dxl
                fl_true = k[I_KLN] * dzl + k[I_KLL] * dxl
            else:
                fn_true = 0.0
                fl_true = dxl / misc[8]
        elif contact and not ideal:
            fn_true = k[I_KNN] * dzl + k[I_KNL] * dxl
            fl_true = k[I_KLN] * dzl + k[I_KLL] * dxl
        elif contact:
            fn_true = setpoint
            fl_true = k[I_KL] * dxl
        else:
            fn_true = 0.0
            fl_true = 0.0
        out[i, 0] = vl
        out[i, 1] = vn
        out[i, 2] = vp
        out[i, 3] = fl_meas
        out[i, 4] = fn_meas
        out[i, 5] = e_mon - es[E_EREF] - d_n
        out[i, 6] = e_last
        out[i, 7] = stg[0]
        out[i, 8] = fl_true
        out[i, 9] = fn_true
        out[i, 10] = z_last
        out[i, 11] = flags
        es[E_T] = t + dt
        es[E_PHASE] = phase
        es[E_SAMPLES] += 1.0
    return n


@dataclass
class Block:
    """``n`` consecutive samples: channel arrays, the first sample's time, a sequence number."""

    seq: int
    t0: float  # s, time of the first sample
    sample_rate: float  # Hz
    data: dict  # channel name -> (n,) array, plus "time"

    @property
    def n(self) -> int:
        return self.data["time"].size


class Engine:
    """One instrument around one contact, advanced block by block.

    ``true`` holds the instrument's actual constants, ``nominal`` the ones
    its calibration believes; the data are computed with the nominal ones.
    """

    def __init__(
        self,
        contact: Parameters,
        normal_force: float,
        drive_speed: float,
        nominal: Instrument | None = None,
        true: Instrument | None = None,
        seed: int = 0,
        rtol: float = 1e-5,
    ):
        nominal = nominal or Instrument()
        true = true or nominal
        if not (normal_force > 0 and math.isfinite(normal_force)):
            raise ParameterError("normal_force", normal_force, "a setpoint > 0 N")
        self.contact = contact
        self.nominal = nominal
        self.true = true
        self.setpoint = float(normal_force)
        self.drive_speed = float(drive_speed)
        self.seed = seed
        daq = nominal.daq
        self.sample_rate = daq.sample_rate
        dt = 1.0 / daq.sample_rate
        self.dt = dt
        rng = np.random.default_rng(seed)
        self._noise_l = HeadNoise(true.lateral_head, daq.sample_rate, rng)
        self._noise_n = HeadNoise(true.normal_head, daq.sample_rate, rng)
        sp = true.springs
        K = sp.stiffness()
        # the contact's lateral spring is the unit's lateral stiffness
        self.k = kernel_vector(
            contact.with_(k_l=1.0 / sp.compliance()[1, 1]), normal_force, 0.0, material.ARCTAN
        )
        self.k[I_KNN], self.k[I_KNL], self.k[I_KLN], self.k[I_KLL] = K[0, 0], K[0, 1], K[1, 0], K[1, 1]
        self.k[I_FN] = normal_force
        kn = nominal.springs.stiffness()
        self.kn = np.array([kn[0, 0], kn[0, 1], kn[1, 0], kn[1, 1]])
        self.hv = _heads_vector(true, nominal)
        aa = daq.antialias()
        self.dq = np.concatenate([aa, [daq.adc_bits, daq.adc_range, daq.oversampling, dt]])
        self.pv = true.piezo.vector(dt)
        loop = nominal.loop
        self.cp = np.array(
            [
                loop.gain,
                loop.integral_time,
                loop.output_low,
                loop.output_high,
                normal_force,
                float(loop.ideal),
            ]
        )
        st = true.stage
        self.sp = np.array([drive_speed, st.acceleration, st.start_delay, st.travel])
        c = sp.compliance()
        self.misc = np.array(
            [
                true.surface_at,
                nominal.approach_speed,
                CONTACT_DETECT,
                rtol,
                daq.adc_range / true.piezo.range,
                c[0, 0],
                c[0, 1],
                0.0,  # rigid reference sample (calibration)
                c[1, 1],
                1.0,  # start the stage by itself after landing and t0 (off: wait for start())
                0.0,  # retracted piezo extension, set below
            ]
        )
        # state
        self.y = np.zeros(5)
        self.es = np.zeros(N_ENGINE)
        self.es[E_H] = 1e-7
        self.pz = np.zeros(N_PIEZO)
        e0 = true.surface_at - nominal.approach_start
        self.misc[10] = e0
        piezo_settle(self.pz, e0)
        self.es[E_EXT] = e0
        self.es[E_CMD] = e0
        self.es[E_EREF] = nominal.surface_at
        self.ctl = np.zeros(N_CONTROLLER)
        self.stg = np.zeros(N_STAGE)
        self.filt = np.zeros(6)
        biquad_settle(e0 * self.misc[4], self.dq, self.filt, 2)
        if loop.ideal:
            self.es[E_PHASE] = LOADED
        self.stats = np.zeros(4, np.int64)
        self.ws = ros2.workspace(5, 3)  # the ideal loop (reduced tier)
        self.wc = sprung_cache()  # the finite loop (sprung tier, written out in scalars)
        zs = float(steady.steady_depth(contact, normal_force, max(drive_speed, 1e-9)))
        fscale = max(normal_force, 1e-6)
        self.atol = np.array([fscale / self.k[I_KL], max(drive_speed, 1e-6), max(zs, contact.z0)]) * rtol
        self.q = daq.oversampling
        self.t_sub = np.zeros(self.q)
        self.y_sub = np.zeros((self.q, 3))
        self.seq = 0
        self.seconds = 0.0
        self.warnings = true.stage.warnings(drive_speed)

    # -- state -------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.es[E_T])

    @property
    def phase(self) -> str:
        return PHASE_NAMES[int(self.es[E_PHASE])]

    @property
    def in_contact(self) -> bool:
        return bool(self.es[E_CONTACT] > 0.5)

    def set_drive_speed(self, value: float):
        if not math.isfinite(value) or value < 0:
            raise ParameterError("drive_speed", value, "a finite number >= 0 m/s")
        self.drive_speed = float(value)
        if self.misc[9] > 0.5 or int(self.es[E_PHASE]) in (SLIDING, MANUAL):
            self.sp[0] = value

    def set_setpoint(self, value: float):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError("normal_force", value, "a setpoint > 0 N")
        self.setpoint = float(value)
        self.cp[4] = value
        self.k[I_FN] = value

    def set_piezo(self, extension: float):
        """Drive the piezo directly to ``extension`` (m), the loop off (calibration)."""
        rng = self.true.piezo.range
        if not (math.isfinite(extension) and 0.0 <= extension <= rng):
            raise ParameterError("piezo_extension", extension, f"a number from 0 to {rng:g} m")
        self.es[E_CMD] = extension
        self.es[E_PHASE] = MANUAL

    # -- commands of a device (see lfa_sim.device) -------------------------------------
    def hold(self):
        """Stay retracted until :meth:`approach` (the device's idle state)."""
        self.misc[9] = 0.0
        self.es[E_PHASE] = RETRACT
        self.sp[0] = 0.0

    def approach(self, setpoint: float | None = None):
        """Bring the tip into contact until the measured F_n reaches the setpoint."""
        if setpoint is not None:
            self.set_setpoint(setpoint)
        self.es[E_PHASE] = APPROACH
        self.es[E_FNMEAS] = min(self.es[E_FNMEAS], 0.0)

    def start(self):
        """Drive the stage at the drive speed (in contact)."""
        self.es[E_PHASE] = SLIDING
        self.sp[0] = self.drive_speed

    def stop(self):
        """Stop the stage; the loop keeps holding F_n."""
        if int(self.es[E_PHASE]) in (SLIDING, MANUAL):
            self.es[E_PHASE] = LOADED
        self.sp[0] = 0.0

    def retract(self):
        """Stop the stage and back the piezo up to where the approach started."""
        self.sp[0] = 0.0
        self.es[E_CMD] = max(self.es[E_CMD], self.es[E_EXT])
        self.es[E_PHASE] = RETRACT

    def home_stage(self):
        """Send the stage back to its origin (a rapid traverse, with the tip retracted)."""
        self.stg[:] = 0.0

    @property
    def retracted(self) -> bool:
        return int(self.es[E_PHASE]) == RETRACT and self.es[E_EXT] <= self.misc[10] + 1e-9

    def apply_calibration(self, lateral_sensitivity: float, normal_sensitivity: float, cross_nl: float):
        """Compute the data with these constants from now on (what a calibration found)."""
        for name, v in (
            ("lateral_sensitivity", lateral_sensitivity),
            ("normal_sensitivity", normal_sensitivity),
        ):
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(name, v, "a finite number > 0 V/m")
        if not (math.isfinite(cross_nl) and 0 <= cross_nl <= 0.1):
            raise ParameterError("cross_nl", cross_nl, "a number from 0 to 0.1")
        from dataclasses import replace

        springs = replace(self.nominal.springs, cross_nl=cross_nl)
        self.nominal = replace(self.nominal, springs=springs)
        kn = springs.stiffness()
        self.kn[:] = [kn[0, 0], kn[0, 1], kn[1, 0], kn[1, 1]]
        self.hv[6] = lateral_sensitivity
        self.hv[9] = normal_sensitivity

    def use_reference_sample(self, rigid: bool = True):
        """Swap the sample for a rigid reference with a lateral stop at the stage's origin."""
        self.misc[7] = 1.0 if rigid else 0.0
        self.stg[:] = 0.0

    def set_gains(self, gain: float, integral_time: float):
        if not (math.isfinite(gain) and gain > 0):
            raise ParameterError("gain", gain, "a finite number > 0 m/N")
        if not (math.isfinite(integral_time) and integral_time > 0):
            raise ParameterError("integral_time", integral_time, "a finite number > 0 s")
        # keep the output where it is (bumpless)
        out = self.ctl[1]
        self.cp[0] = gain
        self.cp[1] = integral_time
        if int(self.es[E_PHASE]) != APPROACH and not self.cp[5] > 0.5:
            pi_bumpless(self.ctl, self.setpoint - self.es[E_FNMEAS], out, gain)

    # -- running -----------------------------------------------------------
    def warm_up(self) -> float:
        """Load (or compile) the tick loop without advancing; returns the seconds it took."""
        import time as _time

        tick = _time.perf_counter()
        _ticks(
            0, self.y, self.es, self.pz, self.ctl, self.stg, self.filt, self.k, self.hv, self.kn, self.dq,
            self.pv, self.cp, self.sp, self.misc, np.zeros(1), np.zeros(1), np.zeros((1, N_CH)), self.stats,
            *self.ws, self.wc, self.atol, self.t_sub, self.y_sub,
        )  # fmt: skip
        return _time.perf_counter() - tick

    def advance(self, n: int) -> Block:
        """The next ``n`` samples."""
        import time as _time

        n = int(n)
        if n < 1:
            raise ParameterError("n", n, "a whole number of samples >= 1")
        t0 = self.time + self.dt
        out = np.empty((n, N_CH))
        nl = self._noise_l.block(n)
        nn = self._noise_n.block(n)
        tick = _time.perf_counter()
        done = _ticks(
            n, self.y, self.es, self.pz, self.ctl, self.stg, self.filt, self.k, self.hv, self.kn, self.dq,
            self.pv, self.cp, self.sp, self.misc, nl, nn, out, self.stats, *self.ws, self.wc,
            self.atol, self.t_sub, self.y_sub,
        )  # fmt: skip
        self.seconds += _time.perf_counter() - tick
        if done != n:
            code = int(self.es[E_STATUS])
            raise SolverError(
                f"the contact integration failed at t = {self.time:.6g} s: "
                f"{STATUS_TEXT.get(code, 'incomplete output')}"
            )
        data = {name: out[:, i] for i, name in enumerate(CHANNELS)}
        data["time"] = t0 + np.arange(n) * self.dt
        block = Block(seq=self.seq, t0=t0, sample_rate=self.sample_rate, data=data)
        self.seq += 1
        return block

    def run(self, seconds: float, block_seconds: float = 1.0):
        """Blocks covering ``seconds`` (s) of instrument time, ``block_seconds`` each."""
        n_total = int(round(seconds * self.sample_rate))
        per = max(1, int(round(block_seconds * self.sample_rate)))
        while n_total > 0:
            m = min(per, n_total)
            yield self.advance(m)
            n_total -= m


def plan(contact: Parameters, normal_force: float, drive_speed: float, nominal: Instrument) -> dict:
    """Which contact model the instrument runs, and what it leaves out (for ``lfa-sim explain``).

    The integration issue's plan, extended: an ideal loop holds F_n, which is
    Eq. (26) (the reduced tier); a finite loop loads the contact through the
    leaf springs (the sprung tier).  The tangential inertia's time scale is
    compared with the sample period; it is kept either way, because the
    tick-loop stepper resolves it at about one step per sample.
    """
    from .physics import stability
    from .trajectory import _inertia_time

    dt = 1.0 / nominal.daq.sample_rate
    z_ss = float(steady.steady_depth(contact, normal_force, max(drive_speed, 1e-12)))
    tau_ss = float(_inertia_time(contact, z_ss))
    tau_min = float(_inertia_time(contact, 5.0 * float(contact.z0)))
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


def concatenate(blocks) -> dict:
    """One dict of arrays from consecutive blocks."""
    blocks = list(blocks)
    return {key: np.concatenate([b.data[key] for b in blocks]) for key in blocks[0].data}


__all__ = ["Engine", "Instrument", "Block", "CHANNELS", "CHANNEL_UNITS", "FLAG_NAMES", "concatenate"]
