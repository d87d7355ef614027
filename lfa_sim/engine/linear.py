"""Steady sliding of the whole instrument and its linear stability, from the tick loop itself.

The instrument is a sampled-data system: per sample period the controller
acts on the last measured normal force, the piezo moves, the contact (sprung
through the leaf springs) is integrated over the period, and the heads'
signals pass the anti-alias filters to the ADC.  Its *one-period map* takes the
state at one sample to the state at the next; steady sliding is a fixed point
of it (in coordinates that move with the stage), and is stable when the
spectral radius of the map's Jacobian there is below 1.

Here the map is the tick loop's own (``ticks.advance`` over one period, on
copies of the engine's arrays), with the heads' noise off, the ADC's
quantisation off (a 6 nm step would hide the derivatives) and a tight contact
tolerance; the fixed point is found by Newton's method on the map, and the
Jacobian by central differences.  It holds whatever the components do inside
a period (the piezo's dynamics, the filters, the loop's delay), because it is
the code that runs them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ..errors import SolverError
from ..instrument.assembly import Instrument
from ..instrument.daq import DQ_BITS
from .layout import (
    E_CMD,
    E_DL,
    E_DN,
    E_EXT,
    E_FNMEAS,
    MANUAL,
    MD_CONTACT,
    MD_IDEAL,
    MD_PHASE,
    N_CH,
    SLIDING,
    ST_RTOL,
)
from .loop import Loop
from .ticks import State, advance, quiet_noise


@dataclass(frozen=True)
class Part:
    """One array's share of the carried state: the tick loop's ``State`` field ``name``, its
    ``slots`` and the smallest scale of each (SI); ``component``, the ``Instrument`` field that
    declared it (None: the engine's own)."""

    name: str
    slots: tuple[int, ...]
    scales: tuple[float, ...]
    component: str | None = None
    controller_input: int | None = None


#: the engine's own carried state: the contact's (the tip's deflection and speed, and the depth
#: or a rate-and-state variable) and the engine's slots: the measured force, the command, the
#: extension and the two calibrated deflections
CONTACT = Part("y", (0, 1, 2), (1e-6, 1e-6, 1e-8))
ENGINE = {E_FNMEAS: 1e-6, E_CMD: 1e-8, E_EXT: 1e-8, E_DL: 1e-8, E_DN: 1e-8}


def carried(instrument: Instrument, *, ideal: bool = False, plant: bool = False) -> tuple[Part, ...]:
    """The state the one-period map carries from one sample to the next, from the components'
    declarations (``period_map``, :class:`~lfa_sim.instrument.component.Carried`): the
    contact's, each component's (those an ideal loop freezes first, then the others, each in the
    order of ``instrument``'s fields), the engine's. ``ideal``: the
    loop holds F_n exactly (what it freezes is left out, and the command and the extension with
    it); ``plant``: the normal-force loop's plant, the controller's state left out and the
    command an input. The stage's absolute position is not carried: nothing in sliding depends
    on it."""
    parts = [CONTACT]
    declared = []
    for f in fields(instrument):
        decl = getattr(type(getattr(instrument, f.name)), "period_map", None)
        if decl is None or (ideal and decl.frozen_when_ideal) or (plant and decl.controller):
            continue
        declared.append((f.name, decl))
    # the actuators (what an ideal loop freezes: the piezo, the controller) first, then the rest,
    # each in the instrument's order: the vector of the releases before the declarations
    declared.sort(key=lambda nd: not nd[1].frozen_when_ideal)
    for name, decl in declared:
        parts.append(
            Part(decl.state or name, tuple(decl.indices()), decl.scales, name, decl.controller_input)
        )
    drop = {E_CMD, E_EXT} if ideal else {E_CMD} if plant else set()
    es = [i for i in ENGINE if i not in drop]
    parts.append(Part("es", tuple(es), tuple(ENGINE[i] for i in es)))
    return tuple(parts)


def scales(parts) -> np.ndarray:
    """The smallest scale of each carried slot, in the carried vector's order."""
    return np.array([s for p in parts for s in p.scales])


def controller_input(parts) -> tuple[str, int]:
    """Where the controller reads the measured normal force: a component's declared slot on the
    loop's path, else the calibrated channel's."""
    found = [(p.name, p.controller_input) for p in parts if p.controller_input is not None]
    if len(found) > 1:
        raise SolverError(f"two components declare the controller's input: {found}")
    return found[0] if found else ("es", E_FNMEAS)


@dataclass
class Linearisation:
    state: np.ndarray  # the fixed point (the carried state)
    jacobian: np.ndarray  # of the one-period map there
    eigenvalues: np.ndarray
    spectral_radius: float
    period_s: float  # the sample period
    residual: float  # |F(s) - s| / |s| at the fixed point
    channels: dict | None = None  # what the instrument measures there (channel -> value)
    engine: object = None  # the engine it was found on (sliding, at that load)
    parts: tuple = ()  # the carried state's layout (:func:`carried`)

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0

    def continuous_rates(self) -> np.ndarray:
        """``log(mu) / T``: what the eigenvalues of the map mean as growth rates (1/s), for those
        the differences resolve (|mu| > 1e-6: faster modes decay within a period)."""
        mu = self.eigenvalues.astype(complex)
        return np.log(mu[np.abs(mu) > 1e-6]) / self.period_s

    def dominant(self) -> complex:
        """The continuous rate of the map's largest eigenvalue (1/s): its real part is the growth
        rate, its imaginary part 2 pi times the frequency."""
        mu = complex(self.eigenvalues[np.argmax(np.abs(self.eigenvalues))])
        return complex(np.log(mu) / self.period_s)


class PeriodMap:
    """The tick loop over one period, on copies of an engine's arrays."""

    def __init__(self, eng, rtol: float = 1e-11, step: float = 1e-4):
        self.eng = eng
        self.step = step  # central differences' step, relative to each component's scale
        c = eng._c  # noqa: SLF001 - the engine package's own facade
        dq = c.dq.copy()
        dq[DQ_BITS] = 52.0  # the ADC without its steps
        st = c.st.copy()
        st[ST_RTOL] = rtol
        self.c = c._replace(dq=dq, st=st, k=c.k.copy())
        self.base = State(*(a.copy() for a in eng._s))  # noqa: SLF001
        self.carried = carried(eng.true, ideal=self.base.md[MD_IDEAL] == 1)
        self.quiet = quiet_noise()  # the map is deterministic: no noise
        self.out = np.empty((1, N_CH))

    def get(self, s: State) -> np.ndarray:
        return np.concatenate([getattr(s, p.name)[list(p.slots)].astype(float) for p in self.carried])

    def _set(self, s: State, x: np.ndarray):
        i = 0
        for p in self.carried:
            n = len(p.slots)
            getattr(s, p.name)[list(p.slots)] = x[i : i + n]
            i += n

    def __call__(self, x: np.ndarray, command: float | None = None) -> np.ndarray:
        """The state a period later; ``command``: the piezo command, held (the loop open)."""
        s = State(*(a.copy() for a in self.base))
        self._set(s, x)
        if command is not None:
            s.es[E_CMD] = command
        c = self.c._replace(k=self.c.k.copy())
        w = self.eng._w  # noqa: SLF001
        done = advance(1, s, c, w, self.quiet, self.out)
        if done != 1 or s.md[MD_CONTACT] != 1:
            raise SolverError(
                "the one-period map left steady sliding (the tip lost contact or a step failed)"
            )
        return self.get(s)

    def outputs(self, x: np.ndarray) -> dict:
        """The channels of the sample the map ends on, from state ``x``."""
        from .layout import CHANNELS

        self(x)
        return {name: float(self.out[0, i]) for i, name in enumerate(CHANNELS)}

    def jacobian(self, x: np.ndarray, scale: np.ndarray, command: float | None = None) -> np.ndarray:
        n = x.size
        J = np.empty((n, n))
        for j in range(n):
            h = self.step * scale[j]
            e = np.zeros(n)
            e[j] = h
            J[:, j] = (self(x + e, command) - self(x - e, command)) / (2 * h)
        return J

    def index(self, name: str, slot: int) -> int:
        """Where ``name``'s slot ``slot`` sits in the carried vector."""
        return index(self.carried, name, slot)


def index(parts, name: str, slot: int) -> int:
    """Where the ``State`` field ``name``'s slot ``slot`` sits in the carried vector."""
    i = 0
    for p in parts:
        if p.name == name and slot in p.slots:
            return i + p.slots.index(slot)
        i += len(p.slots)
    raise KeyError((name, slot))


def linearise(eng, x0: np.ndarray | None = None, newton: int = 20) -> Linearisation:
    """The instrument's steady sliding and its linear stability, for an engine that slides.

    ``eng`` must be in its sliding phase at its drive speed; Newton's method on the map finds
    the fixed point from ``x0`` (default: the engine's present state), even where it is
    unstable and a run would leave it: start it from a nearby fixed point (see
    :func:`scan`), or from a state the engine reached by sliding where it is stable."""
    if int(eng._s.md[MD_PHASE]) != SLIDING:  # noqa: SLF001
        raise SolverError("linearise needs an engine that slides (run it past the landing and the dwell)")
    pm = PeriodMap(eng)
    x = pm.get(pm.base) if x0 is None else np.array(x0, dtype=float)
    scale = np.maximum(np.abs(x), scales(pm.carried))
    J = pm.jacobian(x, scale)
    res = np.inf
    for it in range(newton):  # Newton's chord method, the Jacobian renewed when it converges slowly
        f = pm(x) - x
        r = float(np.max(np.abs(f) / scale))
        if r < 1e-10 or (r > 0.5 * res and r < 1e-8):
            break  # converged, or at the floor the integration's tolerance sets
        if r > 0.25 * res and it:
            J = pm.jacobian(x, scale)
        res = r
        x = x + np.linalg.lstsq(J - np.eye(x.size), -f, rcond=None)[0]
    J = pm.jacobian(x, scale)
    mu = np.linalg.eigvals(J)
    res = float(np.max(np.abs(pm(x) - x) / scale))
    if not res < 1e-6:
        raise SolverError(f"no steady sliding found near the start (Newton's residual {res:.1e})")
    lin = Linearisation(x, J, mu, float(np.max(np.abs(mu))), 1.0 / eng.sample_rate, res)
    lin.channels = pm.outputs(x)
    lin.engine = eng
    lin.parts = pm.carried
    return lin


def scan(scene, forces, settle_s: float = 40.0) -> list:
    """The instrument's linearisation at each normal force of ``forces`` (ascending), by
    continuation: the scene slides ``settle_s`` s at a stable load (half the smallest), and each
    fixed point starts Newton's method for the next."""
    forces = sorted(float(f) for f in forces)
    start = min(forces) * 0.5
    eng = scene.engine()
    eng.set_setpoint(start)
    steps = int(round(settle_s * eng.sample_rate))
    eng.advance(steps)
    x = None
    out = []
    load = start
    for fn in forces:
        # small steps in the load keep Newton's start inside its basin
        for f in np.geomspace(load, fn, max(2, int(np.ceil(np.log(fn / load) / np.log(1.1))) + 1))[1:]:
            eng.set_setpoint(float(f))
            lin = linearise(eng, x)
            x = lin.state
        load = fn
        out.append(lin)
    return out


def boundary(scene, low: float = 0.2e-3, high: float = 0.15, rtol: float = 1e-3, settle_s: float = 40.0):
    """The lowest normal force (N) at which the instrument's steady sliding is unstable, at the
    scene's drive speed; None if it is stable up to ``high``.  Continuation upward in steps of
    10% from ``low`` (where it slides steadily) to bracket ``rho = 1``, then bisection in log F_n
    (each step's Newton starts from the nearest fixed point) to ``rtol``."""
    eng = scene.engine()
    eng.set_setpoint(low)
    eng.advance(int(round(settle_s * eng.sample_rate)))
    lin = linearise(eng)
    if not lin.stable:
        raise SolverError(f"steady sliding is already unstable at {low:g} N: lower the start")
    f_lo, x_lo = low, lin.state
    f = low
    while True:
        f = min(f * 1.1, high)
        eng.set_setpoint(f)
        lin = linearise(eng, x_lo)
        if not lin.stable:
            f_hi = f
            break
        f_lo, x_lo = f, lin.state
        if f >= high:
            return None
    while f_hi / f_lo - 1 > rtol:
        mid = math.sqrt(f_lo * f_hi)
        eng.set_setpoint(mid)
        lin = linearise(eng, x_lo)
        if lin.stable:
            f_lo, x_lo = mid, lin.state
        else:
            f_hi = mid
    return math.sqrt(f_lo * f_hi)


def loop(scene, settle_s: float = 40.0) -> tuple[Loop, Linearisation]:
    """The normal-force loop of the scene's instrument at its steady sliding (the fixed point of
    :func:`scan`), the plant by central differences of the tick loop with the loop open (the piezo
    driven by the command, as in ``move_piezo``)."""
    from ..instrument.controller import LOOP_GAIN, LOOP_TI

    lin = scan(scene, [scene.normal_force], settle_s)[0]
    eng = lin.engine  # sliding at the load: its stage at the drive speed
    pm = PeriodMap(eng)
    pm._set(pm.base, lin.state)  # the closed loop's fixed point
    pm.base.md[MD_PHASE] = MANUAL  # the piezo driven by the command, the loop open
    pm.carried = carried(eng.true, plant=True)  # from here on: the plant's state, the command an input
    x0 = pm.get(pm.base)
    u0 = float(pm.base.es[E_CMD])
    A = pm.jacobian(x0, np.maximum(np.abs(x0), scales(pm.carried)), u0)
    hu = pm.step * max(abs(u0), 1e-9)
    B = ((pm(x0, u0 + hu) - pm(x0, u0 - hu)) / (2 * hu)).reshape(-1, 1)
    C = np.zeros((1, x0.size))
    C[0, pm.index(*controller_input(pm.carried))] = 1.0  # what the next period's controller reads
    cp = eng._c.cp  # noqa: SLF001
    return Loop(A, B, C, float(cp[LOOP_GAIN]), float(cp[LOOP_TI]), 1.0 / eng.sample_rate), lin


__all__ = [
    "linearise",
    "Linearisation",
    "PeriodMap",
    "carried",
    "Part",
    "scan",
    "boundary",
    "loop",
    "Loop",
    "analytic",
    "analytic_ideal",
]


def analytic(lin: Linearisation) -> np.ndarray:
    """The one-period map's Jacobian at ``lin``'s fixed point, derived term by term (the order of
    :func:`carried`), to check the differences against and to take their place where they are not
    fine enough.  Within one period the tick loop is: the PI on the last measured force; the
    piezo's exact zero-order-hold step; the sprung contact integrated with the piezo position
    moving linearly from the old extension to the new (here: the variational equations, exactly,
    by the exponential of the contact's Jacobian augmented with that ramp); the heads' S-curves at
    the analog points (their slopes at the fixed point); the anti-alias biquads stepped at each
    point; the nominal S-curves inverted and the nominal stiffness matrix.  The ADC's steps, the
    noise, the end stops and the slew limit are off or inactive at steady sliding."""
    from scipy.linalg import expm

    from ..instrument.controller import C_INTEGRAL, C_OUTPUT, LOOP_GAIN, LOOP_TI
    from ..instrument.daq import DQ_A1, DQ_A2, DQ_B0, DQ_B1, DQ_B2, DQ_OVERSAMPLING
    from ..instrument.heads import (
        HEAD_OFFSET,
        HEAD_PEAK,
        HEAD_S,
        HV_NOMINAL_LATERAL,
        HV_NOMINAL_NORMAL,
        HV_TRUE_LATERAL,
        HV_TRUE_NORMAL,
        scurve_and_slope,
    )
    from ..instrument.piezo import (
        P_U,
        P_V,
        PV_CREEP,
        PV_G_U,
        PV_G_V,
        PV_HYST,
        PV_PHI_UU,
        PV_PHI_UV,
        PV_PHI_VU,
        PV_PHI_VV,
    )
    from ..instrument.springs import K_NL, K_NN
    from ..physics.parameters import I_ETA, I_KLN, I_KNN, I_L, I_M, I_R, I_TA, I_U0, I_UDOT
    from ..physics.systems import sprung_jacobian
    from .layout import ST_MONITOR, ST_SURFACE

    eng = lin.engine
    c = eng._c  # noqa: SLF001
    if eng._s.md[MD_IDEAL] == 1:  # noqa: SLF001
        raise SolverError("analytic() is for the finite loop (an ideal loop's map is Eq. 26's exp(J T))")
    if c.pv[PV_CREEP] > 0 or c.pv[PV_HYST] > 0:
        raise SolverError("analytic() does not take the piezo's creep or hysteresis")
    parts = lin.parts
    derived = {"y", "pz", "ctl", "filt", "es"}
    extra = [p.component or p.name for p in parts if p.name not in derived]
    if extra:
        raise SolverError(
            f"analytic() derives the shipped components' map only; {', '.join(extra)} "
            "is carried by the numeric map (differences of the tick loop) alone"
        )
    x = lin.state
    T = 1.0 / eng.sample_rate
    q = int(c.dq[DQ_OVERSAMPLING])

    def at(name, slot):
        return index(parts, name, slot)

    x1, x2, z = x[at("y", 0)], x[at("y", 1)], x[at("y", 2)]
    fn_i, cmd_i, ext_i, dl_i, dn_i = (at("es", s) for s in (E_FNMEAS, E_CMD, E_EXT, E_DL, E_DN))
    integ_i, out_i = at("ctl", C_INTEGRAL), at("ctl", C_OUTPUT)
    pu_i, pv_i = at("pz", P_U), at("pz", P_V)
    e_star = x[ext_i]
    surface = c.st[ST_SURFACE]
    n = x.size
    M = np.zeros((n, n))
    # 1. the PI: e = F_set - F_meas; I' = I + e T/Ti; u = Kp (e + I')
    kp, ti = c.cp[LOOP_GAIN], c.cp[LOOP_TI]
    d_cmd = np.zeros(n)
    d_cmd[integ_i] = kp
    d_cmd[fn_i] = -kp * (1.0 + T / ti)
    M[integ_i, integ_i] = 1.0
    M[integ_i, fn_i] = -T / ti
    M[out_i] = d_cmd
    M[cmd_i] = d_cmd
    # 2. the piezo
    pv = c.pv
    d_pu = np.zeros(n)
    d_pu[pu_i], d_pu[pv_i] = pv[PV_PHI_UU], pv[PV_PHI_UV]
    d_pu += pv[PV_G_U] * d_cmd
    d_pv = np.zeros(n)
    d_pv[pu_i], d_pv[pv_i] = pv[PV_PHI_VU], pv[PV_PHI_VV]
    d_pv += pv[PV_G_V] * d_cmd
    M[pu_i], M[pv_i] = d_pu, d_pv
    d_enew = d_pu  # the extension is the linear part's
    M[ext_i] = d_enew
    d_eold = np.zeros(n)
    d_eold[ext_i] = 1.0
    # 3. the contact, with u(tau) = e_old + (e_new - e_old) tau / T - surface
    k = c.k.copy()
    k[I_U0], k[I_UDOT], k[I_TA] = e_star - surface, 0.0, 0.0
    j10, j11, j12, j20, j21, j22 = sprung_jacobian(0.0, x1, x2, z, k)
    cz = (k[I_L] / k[I_ETA]) / (2.0 * math.pi * k[I_R] * z)
    A = np.zeros((5, 5))
    A[0, 1] = 1.0
    A[1, :3] = j10, j11, j12
    A[2, :3] = j20, j21, j22
    A[1, 3] = k[I_KLN] / k[I_M]  # the piezo position through the springs
    A[2, 3] = cz * k[I_KNN]
    A[3, 4] = 1.0  # u' = u_dot
    d_udot = (d_enew - d_eold) / T
    y_at = []
    for j in range(q):
        phi = expm(A * ((j + 1) * T / q))
        rows = np.zeros((3, n))
        rows[:, [at("y", 0), at("y", 1), at("y", 2)]] = phi[:3, :3]
        rows += np.outer(phi[:3, 3], d_eold) + np.outer(phi[:3, 4], d_udot)
        y_at.append(rows)
    M[[at("y", 0), at("y", 1), at("y", 2)]] = y_at[-1]
    # 4. the heads at the analog points (true constants), the piezo monitor
    hv = c.hv
    off_l, off_n = hv[HV_TRUE_LATERAL + HEAD_OFFSET], hv[HV_TRUE_NORMAL + HEAD_OFFSET]
    _, sl = scurve_and_slope(-x1 + off_l, hv[HV_TRUE_LATERAL + HEAD_S], hv[HV_TRUE_LATERAL + HEAD_PEAK])
    _, sn = scurve_and_slope(
        e_star - surface - z + off_n, hv[HV_TRUE_NORMAL + HEAD_S], hv[HV_TRUE_NORMAL + HEAD_PEAK]
    )
    pmon = c.st[ST_MONITOR]
    inputs = {0: [], 1: [], 2: []}
    for j in range(q):
        th = (j + 1.0) / q
        d_ej = d_eold + th * (d_enew - d_eold)
        inputs[0].append(-sl * y_at[j][0])
        inputs[1].append(sn * (d_ej - y_at[j][2]))
        inputs[2].append(pmon * d_ej)
    # 5. the biquads, stepped at each point (direct form II transposed)
    dq = c.dq
    b0, b1, b2, a1, a2 = dq[DQ_B0], dq[DQ_B1], dq[DQ_B2], dq[DQ_A1], dq[DQ_A2]
    outs = {}
    for ch in range(3):
        s0 = np.zeros(n)
        s1 = np.zeros(n)
        s0[at("filt", 2 * ch)] = 1.0
        s1[at("filt", 2 * ch + 1)] = 1.0
        y = None
        for xin in inputs[ch]:
            y = b0 * xin + s0
            s0, s1 = b1 * xin - a1 * y + s1, b2 * xin - a2 * y
        M[at("filt", 2 * ch)], M[at("filt", 2 * ch + 1)] = s0, s1
        outs[ch] = y
    # 6. the nominal S-curves inverted, and the nominal stiffness matrix
    _, nsl = scurve_and_slope(x[dl_i] + hv[HV_NOMINAL_LATERAL + HEAD_OFFSET], hv[HV_NOMINAL_LATERAL + HEAD_S],
                              hv[HV_NOMINAL_LATERAL + HEAD_PEAK])  # fmt: skip
    _, nsn = scurve_and_slope(x[dn_i] + hv[HV_NOMINAL_NORMAL + HEAD_OFFSET], hv[HV_NOMINAL_NORMAL + HEAD_S],
                              hv[HV_NOMINAL_NORMAL + HEAD_PEAK])  # fmt: skip
    d_dl = outs[0] / nsl
    d_dn = outs[1] / nsn
    M[dl_i], M[dn_i] = d_dl, d_dn
    M[fn_i] = c.kn[K_NN] * d_dn + c.kn[K_NL] * d_dl
    return M


def analytic_ideal(lin: Linearisation) -> np.ndarray:
    """With an ideal loop (F_n held exactly: the reduced tier, Eq. 26), the map's contact block:
    ``exp(J T)``, J the reduced tier's Jacobian at the fixed point, the tick loop's own kernel
    vector (its true springs, its smooth law).  The rest of the map (the heads' filters, the
    measured force) is driven by the contact and does not act back, so its eigenvalues are the
    filters' own and the contact's are these."""
    from scipy.linalg import expm

    from ..physics.systems import reduced_jac

    eng = lin.engine
    if eng._s.md[MD_IDEAL] != 1:  # noqa: SLF001
        raise SolverError("analytic_ideal() is for an ideal loop")
    J = np.zeros((3, 3))
    reduced_jac(0.0, np.array(lin.state[:3]), eng._c.k.copy(), J)  # noqa: SLF001
    return expm(J / eng.sample_rate)
