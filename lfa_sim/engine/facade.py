"""The engine's Python facade: the one place that builds and touches the packed arrays.

The device, the calibration and the benchmarks call its named methods and
properties; the compiled tick loop (:mod:`.ticks`) reads the arrays through
the slots of :mod:`.layout` and of the components.
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, fields, replace

import numpy as np

from ..errors import ParameterError, SolverError
from ..instrument.assembly import Instrument
from ..instrument.controller import C_OUTPUT, LOOP_GAIN, LOOP_SETPOINT, LOOP_TI, N_CONTROLLER, pi_bumpless
from ..instrument.daq import F_PIEZO, N_FILTER_STATE, biquad_settle
from ..instrument.heads import (
    HEAD_OFFSET,
    HEAD_S,
    HV_NOMINAL_LATERAL,
    HV_NOMINAL_NORMAL,
    pack_heads,
    pack_noise,
)
from ..instrument.piezo import N_PIEZO, piezo_settle
from ..instrument.springs import K_LL, K_LN, K_NL, K_NN
from ..instrument.stage import N_STAGE, S_COMMAND, S_POSITION, S_SPEED
from ..numerics import ros2
from ..numerics.sprung_ros2 import cache as sprung_cache
from ..numerics.toolbox import N_STATS, S_STEPS, STATUS_TEXT
from ..physics import material, rate_state, steady
from ..physics.parameters import I_FN, I_KL, I_KLL, I_KLN, I_KNL, I_KNN, Parameters, kernel_vector
from . import faults
from .contact_point import ContactFinder
from .faults import Injector
from .layout import (
    APPROACH,
    CH_DEPTH,
    CH_NORMAL_FORCE,
    CH_PIEZO_MONITOR,
    CHANNELS,
    E_CMD,
    E_DL,
    E_DN,
    E_EREF,
    E_EXT,
    E_FNMEAS,
    E_H,
    E_T,
    E_TPHASE,
    LOADED,
    MANUAL,
    MD_AUTOSTART,
    MD_CONTACT,
    MD_IDEAL,
    MD_PHASE,
    MD_RATE_STATE,
    MD_RIGID,
    MD_SAMPLES,
    MD_STATUS,
    N_CH,
    N_ENGINE,
    N_MODES,
    N_SETTINGS,
    PHASE_NAMES,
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
from .ticks import Noise, Settings, State, Work, advance

#: the largest head offset a tare may set (m): the schema's limit on a head's offset
TARE_LIMIT = 1e-3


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
        self.drive_speed = float(drive_speed)
        self.seed = seed
        daq = nominal.daq
        self.sample_rate = daq.sample_rate
        dt = 1.0 / daq.sample_rate
        self.dt = dt
        rng = np.random.default_rng(seed)
        self._noise = Noise(rng, *pack_noise([true.lateral_head, true.normal_head], daq.sample_rate, rng))
        springs = true.springs
        K = springs.stiffness()
        c = springs.compliance()
        # the contact's lateral spring is the unit's lateral stiffness
        rsf = rate_state.is_rate_state(contact.law)
        if rsf:
            code = rate_state.CODES[contact.law]
        else:
            code = material.law(material.law(contact.law).smooth).code  # the tick loop's tier has inertia
        k = kernel_vector(contact.with_(k_l=1.0 / c[1, 1]), normal_force, 0.0, code)
        k[I_KNN], k[I_KNL], k[I_KLN], k[I_KLL] = K[0, 0], K[0, 1], K[1, 0], K[1, 1]
        k[I_FN] = normal_force
        st = np.zeros(N_SETTINGS)
        st[ST_SURFACE] = true.approach.surface_at
        st[ST_APPROACH_SPEED] = nominal.approach.approach_speed
        st[ST_RTOL] = rtol
        st[ST_MONITOR] = daq.adc_range / true.piezo.range
        st[ST_C_NN] = c[0, 0]
        st[ST_C_NL] = c[0, 1]
        st[ST_C_LL] = c[1, 1]
        e0 = true.approach.surface_at - nominal.approach.approach_start
        st[ST_RETRACTED] = e0
        fscale = max(normal_force, 1e-6)
        if rsf:
            # a fresh contact starts in steady state at the law's reference speed
            _, st[ST_THETA1], st[ST_THETA2] = rate_state.steady_state(contact, contact.v_ref)
            v_ = max(drive_speed, contact.v_ref)
            th = [contact.d_c / v_, contact.d_c2 / v_]
            atol = np.array([contact.a * fscale / k[I_KL], *th]) * rtol
        else:
            zs = float(steady.steady_depth(contact, normal_force, max(drive_speed, 1e-9)))
            atol = np.array([fscale / k[I_KL], max(drive_speed, 1e-6), max(zs, contact.z0)]) * rtol
        settings = dict(
            k=k,
            hv=pack_heads(true.lateral_head, true.normal_head, nominal.lateral_head, nominal.normal_head),
            kn=nominal.springs.pack_stiffness(),
            dq=daq.pack(),
            pv=true.piezo.pack(dt),
            cp=nominal.loop.pack(normal_force),
            sp=true.stage.pack(),
            st=st,
            atol=atol,
        )
        self._c = Settings(
            **settings, **_components(true, Settings, settings, lambda c: c.pack(dt), "_settings")
        )
        # state
        es = np.zeros(N_ENGINE)
        es[E_H] = 1e-7
        es[E_EXT] = e0
        es[E_CMD] = e0
        es[E_EREF] = nominal.approach.surface_at
        md = np.zeros(N_MODES, np.int64)
        md[MD_IDEAL] = 1 if nominal.loop.ideal else 0
        md[MD_AUTOSTART] = 1
        md[MD_RATE_STATE] = 1 if rsf else 0
        if nominal.loop.ideal:
            md[MD_PHASE] = LOADED
        pz = np.zeros(N_PIEZO)
        piezo_settle(pz, e0)
        stg = np.zeros(N_STAGE)
        stg[S_COMMAND] = drive_speed
        filt = np.zeros(N_FILTER_STATE)
        biquad_settle(e0 * st[ST_MONITOR], self._c.dq, filt, F_PIEZO)
        state = dict(y=np.zeros(5), es=es, md=md, pz=pz, ctl=np.zeros(N_CONTROLLER), stg=stg, filt=filt)
        self._s = State(**state, **_components(true, State, state, lambda c: c.new_state()))
        q = daq.oversampling
        # the ideal loop and a rate-and-state contact run the generic ROS2 (wc None: the tick
        # loop is compiled with it alone); the finite loop the scalar one on the sprung tier,
        # whose Jacobian cache is wc
        f0, f1, k1, k2, u, ynew, ft, J, M, piv, jstate = ros2.workspace(5, 3)
        wc = None if (rsf or nominal.loop.ideal) else sprung_cache()
        self._w = Work(
            stats=np.zeros(N_STATS, np.int64), wc=wc, t_sub=np.zeros(q), y_sub=np.zeros((q, 3)),
            sub=np.zeros((5, q)),
            f0=f0, f1=f1, k1=k1, k2=k2, u=u, ynew=ynew, ft=ft, J=J, M=M, piv=piv, jstate=jstate,
            dist=np.zeros((2, 1)),
        )  # fmt: skip
        self.seq = 0
        self.seconds = 0.0
        self.warnings = true.stage.warnings(drive_speed)
        self.faults = Injector(self, seed)  # faults on demand (none: the tick loop as ever)
        self.contact_point = ContactFinder()  # the depth channel's zero, at every approach
        self._fed = 0  # samples of this approach the finder has taken
        if int(md[MD_PHASE]) == APPROACH:
            self._arm()

    # -- state -------------------------------------------------------------
    @property
    def time(self) -> float:
        """Instrument time of the last sample (s)."""
        return float(self._s.es[E_T])

    def continue_clock(self, t: float):
        """Start this engine's clock at ``t`` (s), where another one's stopped: an instrument
        restarted after a failure keeps its time line (and its blocks' times increasing)."""
        self._s.es[E_T] = float(t)
        self._s.es[E_TPHASE] = float(t)

    @property
    def phase(self) -> str:
        return PHASE_NAMES[int(self._s.md[MD_PHASE])]

    @property
    def in_contact(self) -> bool:
        return bool(self._s.md[MD_CONTACT] == 1)

    @property
    def setpoint(self) -> float:
        """The normal force the loop holds (N)."""
        return float(self._c.cp[LOOP_SETPOINT])

    @property
    def loop_gain(self) -> float:
        """The loop's P-gain (m/N)."""
        return float(self._c.cp[LOOP_GAIN])

    @property
    def loop_integral_time(self) -> float:
        """The loop's integral time (s)."""
        return float(self._c.cp[LOOP_TI])

    @property
    def piezo_range(self) -> float:
        """The piezo's travel (m)."""
        return float(self.true.piezo.range)

    @property
    def piezo_monitor_gain(self) -> float:
        """Volts of the piezo monitor per metre of extension (V/m)."""
        return float(self._c.st[ST_MONITOR])

    @property
    def samples(self) -> int:
        """Samples advanced since the engine was made."""
        return int(self._s.md[MD_SAMPLES])

    @property
    def steps(self) -> int:
        """Steps the contact stepper took (accepted and rejected)."""
        return int(self._w.stats[S_STEPS])

    @property
    def steps_per_sample(self) -> float:
        return self.steps / max(1, self.samples)

    def set_drive_speed(self, value: float):
        if not math.isfinite(value) or value < 0:
            raise ParameterError("drive_speed", value, "a finite number >= 0 m/s")
        self.drive_speed = float(value)
        if self._s.md[MD_AUTOSTART] == 1 or int(self._s.md[MD_PHASE]) in (SLIDING, MANUAL):
            self._s.stg[S_COMMAND] = value

    def set_setpoint(self, value: float):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError("normal_force", value, "a setpoint > 0 N")
        self._c.cp[LOOP_SETPOINT] = value
        self._c.k[I_FN] = value

    def set_piezo(self, extension: float):
        """Drive the piezo directly to ``extension`` (m), the loop off (calibration)."""
        rng = self.true.piezo.range
        if not (math.isfinite(extension) and 0.0 <= extension <= rng):
            raise ParameterError("piezo_extension", extension, f"a number from 0 to {rng:g} m")
        self._s.es[E_CMD] = extension
        self._s.md[MD_PHASE] = MANUAL

    def drive_stage(self):
        """Drive the stage at the drive speed from now on (in the manual phase)."""
        self._s.stg[S_COMMAND] = self.drive_speed

    # -- commands of a device (see lfa_sim.device.core) -------------------------------------
    def hold(self):
        """Stay retracted until :meth:`approach` (the device's idle state)."""
        self._s.md[MD_AUTOSTART] = 0
        self._s.md[MD_PHASE] = RETRACT
        self._s.stg[S_COMMAND] = 0.0

    def approach(self, setpoint: float | None = None):
        """Bring the tip into contact until the measured F_n reaches the setpoint."""
        if setpoint is not None:
            self.set_setpoint(setpoint)
        self._s.md[MD_PHASE] = APPROACH
        self._s.es[E_FNMEAS] = min(self._s.es[E_FNMEAS], 0.0)
        self._arm()

    def _arm(self):
        self.contact_point.arm(self.setpoint)
        self._fed = 0
        self._landed = 0  # samples since the approach ended

    def start(self):
        """Drive the stage at the drive speed (in contact)."""
        self._s.md[MD_PHASE] = SLIDING
        self._s.stg[S_COMMAND] = self.drive_speed

    def stop(self):
        """Stop the stage; the loop keeps holding F_n."""
        if int(self._s.md[MD_PHASE]) in (SLIDING, MANUAL):
            self._s.md[MD_PHASE] = LOADED
        self._s.stg[S_COMMAND] = 0.0

    def retract(self):
        """Stop the stage and back the piezo up to where the approach started."""
        es = self._s.es
        self._s.stg[S_COMMAND] = 0.0
        es[E_CMD] = max(es[E_CMD], es[E_EXT])
        self._s.md[MD_PHASE] = RETRACT
        self.contact_point.disarm()

    def home_stage(self):
        """Send the stage back to its origin (a rapid traverse, with the tip retracted)."""
        self._s.stg[S_POSITION] = 0.0
        self._s.stg[S_SPEED] = 0.0

    @property
    def retracted(self) -> bool:
        s = self._s
        return int(s.md[MD_PHASE]) == RETRACT and s.es[E_EXT] <= self._c.st[ST_RETRACTED] + 1e-9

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
        springs = replace(self.nominal.springs, cross_nl=cross_nl)
        self.nominal = replace(self.nominal, springs=springs)
        self._c.kn[:] = springs.pack_stiffness()
        self._c.hv[HV_NOMINAL_LATERAL + HEAD_S] = lateral_sensitivity
        self._c.hv[HV_NOMINAL_NORMAL + HEAD_S] = normal_sensitivity

    def tare(self, lateral_force: float, normal_force: float):
        """Zero the force channels: ``lateral_force`` and ``normal_force`` (N, the mean measured
        with the tip out of contact) are read as zero from now on.  The heads' nominal offsets
        (the deflection each reads as zero) take the deflections those forces mean, through the
        nominal stiffness matrix, as a real instrument's tare does."""
        for name, v in (("lateral_force", lateral_force), ("normal_force", normal_force)):
            if not math.isfinite(v):
                raise ParameterError(name, v, "a finite force in N")
        c = self._c
        k = np.array([[c.kn[K_NN], c.kn[K_NL]], [c.kn[K_LN], c.kn[K_LL]]])
        d_n, d_l = np.linalg.solve(k, [normal_force, lateral_force])
        for start, d in ((HV_NOMINAL_LATERAL, d_l), (HV_NOMINAL_NORMAL, d_n)):
            off = c.hv[start + HEAD_OFFSET] + d
            if abs(off) > TARE_LIMIT:
                raise ParameterError(
                    "tare",
                    off,
                    f"a head offset within {TARE_LIMIT:g} m (the signal is not the drift of a "
                    "free head: is the tip out of contact?)",
                )
            c.hv[start + HEAD_OFFSET] = off
        # the inversion's last deflections follow, so that the next sample starts on the new zero
        self._s.es[E_DL] -= d_l
        self._s.es[E_DN] -= d_n

    def use_reference_sample(self, rigid: bool = True):
        """Swap the sample for a rigid reference with a lateral stop at the stage's origin."""
        self._s.md[MD_RIGID] = 1 if rigid else 0
        self._s.stg[S_POSITION] = 0.0
        self._s.stg[S_SPEED] = 0.0

    def set_gains(self, gain: float, integral_time: float):
        """The loop's P-gain (m/N) and integral time (s), checked with the loop's own quantities
        (the ranges the scene's ``[loop]`` and the device's parameters take), bumpless."""
        from ..instrument.controller import FeedbackLoop
        from ..quantity import OutOfSchema, quantities

        q = quantities(FeedbackLoop)
        for name, value in (("gain", gain), ("integral_time", integral_time)):
            try:
                q[name].check(value)
            except OutOfSchema as exc:
                raise ParameterError(name, value, exc.expected) from None
        cp, s = self._c.cp, self._s
        out = s.ctl[C_OUTPUT]  # keep the output where it is (bumpless)
        cp[LOOP_GAIN] = gain
        cp[LOOP_TI] = integral_time
        if int(s.md[MD_PHASE]) != APPROACH and s.md[MD_IDEAL] != 1:
            pi_bumpless(s.ctl, self.setpoint - s.es[E_FNMEAS], out, gain)

    # -- faults on demand (lfa_sim.engine.faults) -------------------------------------------
    def inject(self, kind: str, size=None, *, at=None, at_position=None, duration=None, **params) -> dict:
        """A fault of the instrument: from ``at`` (s; default: the next sample) or when the stage
        reaches ``at_position`` (m), for ``duration`` s (default: until cleared), of ``size`` in
        its kind's unit (default: the kind's). Returns it as a dict."""
        f = faults.make(kind, size, at=at, at_position=at_position, duration=duration, **params)
        return self.faults.add(f).as_dict()

    def clear_injected(self) -> int:
        """End every injected fault now, the instrument as it was; returns how many were on or due."""
        return self.faults.clear()

    # -- running -----------------------------------------------------------
    def warm_up(self) -> float:
        """Load (or compile) the tick loop without advancing; returns the seconds it took."""
        tick = _time.perf_counter()
        advance(0, self._s, self._c, self._w, self._noise, np.zeros((1, N_CH)))
        return _time.perf_counter() - tick

    def advance(self, n: int) -> Block:
        """The next ``n`` samples."""
        n = int(n)
        if n < 1:
            raise ParameterError("n", n, "a whole number of samples >= 1")
        t0 = self.time + self.dt
        out = np.empty((n, N_CH))
        parked = self.retracted
        tick = _time.perf_counter()
        if self.faults.idle:
            done = advance(n, self._s, self._c, self._w, self._noise, out)
        else:
            done = self.faults.run(n, out, self._ticks)
        self.seconds += _time.perf_counter() - tick
        if parked and self.retracted:
            self.contact_point.free(out[:done, CH_NORMAL_FORCE])
        elif self.contact_point.armed and self.contact_point.found is None:
            self._find_contact(out[:done])
            if int(self._s.md[MD_PHASE]) != APPROACH:
                self._landed += done
                if self._landed > self.sample_rate and self.contact_point.found is None:
                    self.contact_point.give_up()  # a second past the landing: no contact to find
        if done != n:
            code = int(self._s.md[MD_STATUS])
            raise SolverError(
                f"the contact integration failed at t = {self.time:.6g} s: "
                f"{STATUS_TEXT.get(code, 'incomplete output')}"
            )
        data = {name: out[:, i] for i, name in enumerate(CHANNELS)}
        data["time"] = t0 + np.arange(n) * self.dt
        block = Block(seq=self.seq, t0=t0, sample_rate=self.sample_rate, data=data)
        self.seq += 1
        return block

    def _ticks(self, n: int, out: np.ndarray) -> int:
        return advance(n, self._s, self._c, self._w, self._noise, out)

    def _find_contact(self, out: np.ndarray):
        """Look for this approach's contact point in a block; once found, the depth channel's
        zero is set there, from the onset's sample on (in this block; the next blocks are
        computed with it)."""
        es = self._s.es
        raw = out[:, CH_DEPTH] + es[E_EREF]  # the depth signal before its zero
        found = self.contact_point.feed(
            out[:, CH_NORMAL_FORCE], raw, out[:, CH_PIEZO_MONITOR] / self._c.st[ST_MONITOR]
        )
        first = self._fed
        self._fed += out.shape[0]
        if found is None:
            return
        onset, zero = found
        k = max(0, onset - first)
        out[k:, CH_DEPTH] = raw[k:] - zero
        es[E_EREF] = zero

    def run(self, seconds: float, block_seconds: float = 1.0):
        """Blocks covering ``seconds`` (s) of instrument time, ``block_seconds`` each."""
        n_total = int(round(seconds * self.sample_rate))
        per = max(1, int(round(block_seconds * self.sample_rate)))
        while n_total > 0:
            m = min(per, n_total)
            yield self.advance(m)
            n_total -= m


def _components(inst: Instrument, group, done: dict, make, suffix: str = "") -> dict:
    """The arrays of the components packed by their own protocol: the field of ``group`` (the
    tick loop's :data:`State`, or :data:`Settings` with ``suffix="_settings"``) named as the
    component's field of :class:`Instrument` plus ``suffix``, filled by ``make(component)``
    (``new_state()`` or ``pack(dt)``)."""
    out = {}
    for f in fields(inst):
        name = f.name + suffix
        if name in group._fields and name not in done:
            out[name] = make(getattr(inst, f.name))
    return out


def concatenate(blocks) -> dict:
    """One dict of arrays from consecutive blocks."""
    blocks = list(blocks)
    return {key: np.concatenate([b.data[key] for b in blocks]) for key in blocks[0].data}


__all__ = ["Engine", "Block", "concatenate"]
