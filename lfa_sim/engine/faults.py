"""Faults on demand: what goes wrong on a real LFA, made to go wrong on purpose.

Each kind of fault acts where it acts on the real instrument, so that it shows where the real one
would show it — in the channels, the flags, the loop's response — through the same tick loop:

- the heads: a laser losing power (the true head's sensitivity falls: the signal sags, the loop
  misreads the force, and the sum signal, a flag, says why), the mirror driven past its peak and a
  drift step (the true head's offset moves: temperature, a knock), ADC over-range, a noise burst and
  mains pickup (volts at the ADC input, sample by sample: ``Work.dist``);
- the actuators: the piezo at the end of its range (the sample's surface recedes, as a tilted or
  thermally drifting sample does, beyond what the piezo reaches), piezo creep and hysteresis
  (switched on in the true piezo from its present state, so nothing jumps), a stage that stalls;
- the contact: tip wear (R grows with the distance slid), a contaminated patch (sigma0 or c
  changed over a range of stage positions), a film that ends (past a stage position the tip runs
  on a hard substrate).

The computer's faults (dropped blocks, a stalled server, dropped connections, a restart) belong to
the device and are listed here beside them (:data:`KINDS`), so that one table describes them all.

A fault starts at an instrument time or a stage position, lasts ``duration`` s (``inf``: until
cleared) and has a ``size`` in its kind's unit. Anything random (a noise burst) is drawn from a
generator seeded by the scene's seed and the fault's place in the schedule, so a run repeats bit
for bit; with no fault the tick loop runs exactly as before (its disturbance rows are not read).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..instrument.heads import HEAD_OFFSET, HEAD_PEAK, HEAD_S, HV_TRUE_LATERAL, HV_TRUE_NORMAL
from ..instrument.piezo import P_CREEP, P_PLAY, P_U, PV_CREEP, PV_CREEP_A, PV_HYST, PV_HYST_WEIGHT
from ..instrument.stage import S_COMMAND, S_POSITION, S_SPEED, STAGE_ACCELERATION
from ..physics.parameters import (
    I_C,
    I_ETA,
    I_FLUIDITY,
    I_FN,
    I_INV_2PIR,
    I_KL,
    I_LAW,
    I_R,
    I_SIGMA0,
    I_SQRT_2R,
    I_VISC,
    I_VS,
    I_Z0,
    kernel_vector,
)
from ..quantity import OutOfSchema, Quantity
from .layout import CH_FLAGS, FLAG_LOW_LIGHT_LATERAL, FLAG_LOW_LIGHT_NORMAL, MD_DISTURBED, ST_SURFACE

#: samples per piece of a block while the tip wears (10 ms at 10 kHz: at 28 um/s and 2% growth
#: per distance slid, R grows by 6 nm from one piece to the next)
PIECE = 100
HEADS = ("lateral", "normal")
#: the kernel vector's slots a contact fault changes (the film's and the tip's, and what follows
#: from them); the springs', the operating point's and the loop's own per-period slots are left be
CONTACT_SLOTS = (I_C, I_ETA, I_SIGMA0, I_R, I_Z0, I_VISC, I_FLUIDITY, I_SQRT_2R, I_INV_2PIR)
LOW_LIGHT = 0.9  # the sum signal flags a head whose light is below this fraction of its power


@dataclass(frozen=True)
class Kind:
    """A kind of fault: what it is, its size (unit, limits, default) and its other parameters, and
    where the real instrument shows it."""

    name: str
    group: str  # heads, actuators, contact, computer
    help: str
    size: Quantity
    default_size: float
    shows: str
    params: dict = field(default_factory=dict)  # name -> (Quantity, default)
    device: bool = False  # the device's (the computer's), not the engine's

    def describe(self) -> dict:
        out = {
            "group": self.group,
            "description": self.help,
            "shows": self.shows,
            "size": {**self.size.metadata(), "default": self.default_size},
        }
        if self.params:
            out["parameters"] = {n: {**q.metadata(), "default": d} for n, (q, d) in self.params.items()}
        return out


_HEAD = {"head": (Quantity("", "the head it strikes", kind="enum", choices=HEADS), "lateral")}

KINDS: dict[str, Kind] = {
    k.name: k
    for k in (
        Kind(
            "head_power_loss",
            "heads",
            "the head's laser loses power: its signal sags by the fraction lost",
            Quantity("1", "fraction of the laser's power lost", 0.0, 1.0),
            0.5,
            "the head's force channel reads low by the fraction (the loop pushes harder on a normal head); "
            "the sum signal's flag (lateral/normal head light low) while under 90%",
            _HEAD,
        ),
        Kind(
            "mirror_past_peak",
            "heads",
            "the head's mirror is moved past the S-curve's peak (a knock, a bad "
            "alignment): the voltage is ambiguous there",
            Quantity("m", "deflection added to the head's", 0.0, 1e-3),
            30e-6,
            "the head-past-its-peak flag; the force channel folds back",
            _HEAD,
        ),
        Kind(
            "adc_over_range",
            "heads",
            "an offset at the ADC input drives it past its range",
            Quantity("V", "offset at the ADC input", -100.0, 100.0),
            12.0,
            "the ADC-over-range flag; the channel stuck at full scale",
            _HEAD,
        ),
        Kind(
            "noise_burst",
            "heads",
            "a burst of white noise in the head (vibration, a loose cable)",
            Quantity("m", "rms of the added noise, as deflection", 0.0, 1e-5),
            50e-9,
            "the channel's spread grows by the burst's rms (in force: times the stiffness)",
            _HEAD,
        ),
        Kind(
            "mains_pickup",
            "heads",
            "mains pickup at the ADC input: the line frequency and its odd harmonics "
            "(amplitudes 1, 1/3, 1/5)",
            Quantity("V", "amplitude of the fundamental", 0.0, 10.0),
            0.01,
            "lines at f, 3f, 5f in the channel's spectrum",
            {**_HEAD, "frequency": (Quantity("Hz", "the line frequency (50 or 60)", 40.0, 70.0), 50.0)},
        ),
        Kind(
            "drift_step",
            "heads",
            "the head's zero steps (a temperature step, a knock)",
            Quantity("m", "step of the head's offset, as deflection", -1e-4, 1e-4),
            0.2e-6,
            "a step in the force channel (the stiffness times the step; the loop follows a normal head's)",
            _HEAD,
        ),
        Kind(
            "piezo_end_of_range",
            "actuators",
            "the sample's surface recedes (tilt, thermal drift) beyond what the piezo reaches",
            Quantity("m", "how far the surface recedes", 0.0, 1e-3),
            100e-6,
            "the loop's output limited, the piezo at its end stop (flags); F_n lost, the tip out of contact",
        ),
        Kind(
            "piezo_creep",
            "actuators",
            "the piezo creeps: a fraction of every move follows with a lag",
            Quantity("1", "fraction of a move that creeps", 0.0, 0.5),
            0.1,
            "the piezo monitor's step response has a slow tail of the fraction",
            {"creep_time": (Quantity("s", "time constant of the creep", 1e-3, 1e4), 1.0)},
        ),
        Kind(
            "piezo_hysteresis",
            "actuators",
            "the piezo's hysteresis (a play operator) grows",
            Quantity("m", "width of the play", 0.0, 1e-4),
            1e-6,
            "the piezo monitor lags a reversing command by the play's half width",
            {"weight": (Quantity("1", "weight of the play in the output", 0.0, 1.0), 0.5)},
        ),
        Kind(
            "stage_stall",
            "actuators",
            "the stage stalls: the motor runs, the stage does not move",
            Quantity("1", "unused (the stall is whole)", 0.0, 1.0),
            1.0,
            "the stage position stands while the instrument is sliding; the springs unload",
        ),
        Kind(
            "tip_wear",
            "contact",
            "the tip wears: its radius grows with the distance slid",
            Quantity("1", "growth of R per distance slid (m/m)", 0.0, 1.0),
            0.02,
            "the depth falls as R grows (the steady depth of the larger tip)",
        ),
        Kind(
            "contaminated_patch",
            "contact",
            "a contaminated patch of the film over a range of stage positions: "
            "its yield stress and shear factor scaled",
            Quantity("1", "factor on sigma0 in the patch", 0.01, 100.0),
            0.5,
            "the friction force and the depth change while the tip is on the patch",
            {
                "width": (Quantity("m", "length of the patch along the stage", 1e-9, 1.0), 50e-6),
                "c_factor": (Quantity("1", "factor on c in the patch", 0.01, 100.0), 1.0),
            },
        ),
        Kind(
            "film_end",
            "contact",
            "the film ends: from here on the tip runs on the hard substrate",
            Quantity("Pa", "yield stress of the substrate", 1e7, 1e11),
            2e9,
            "the depth falls to the substrate's few nanometres; the friction force changes",
            {"modulus": (Quantity("Pa", "reduced modulus of the substrate", 1e8, 1e12), 70e9)},
        ),
        Kind(
            "dropped_blocks",
            "computer",
            "data blocks dropped on the live stream",
            Quantity("1", "blocks dropped", 1, 1000, kind="int"),
            3,
            "gaps in the blocks' sequence numbers; the driver fetches the blocks from the ring",
            device=True,
        ),
        Kind(
            "server_stall",
            "computer",
            "the server stalls (a full disk, a swapping host)",
            Quantity("s", "how long it stalls", 0.01, 60.0),
            3.0,
            "no replies and no blocks for that long; a lease that lapses in it makes the instrument safe",
            device=True,
        ),
        Kind(
            "drop_connections",
            "computer",
            "every connection dropped (a network outage)",
            Quantity("1", "unused", 0.0, 1.0),
            1.0,
            "in-flight requests lost (the driver retries them); the live stream resumes after a gap",
            device=True,
        ),
        Kind(
            "restart",
            "computer",
            "the server restarts: a new session, the instrument retracted",
            Quantity("1", "unused", 0.0, 1.0),
            1.0,
            "a new session (SessionChanged in the driver); the instrument idle and retracted",
            device=True,
        ),
    )
}


@dataclass
class Fault:
    """One fault, scheduled or on."""

    kind: str
    size: float
    at: float | None = None  # s of instrument time (None with at_position: when the stage gets there)
    at_position: float | None = None  # m of stage position
    duration: float = math.inf  # s
    params: dict = field(default_factory=dict)
    index: int = 0  # its place in the schedule: its random draws' seed
    start: float | None = None  # instrument time it began (s), once on
    slid_from: float = 0.0  # stage position when it began (tip wear)

    @property
    def head(self) -> int:
        return HEADS.index(self.params.get("head", "lateral"))

    def as_dict(self) -> dict:
        out = {"kind": self.kind, "size": self.size, "duration": self.duration, **self.params}
        if self.at is not None:
            out["at"] = self.at
        if self.at_position is not None:
            out["at_position"] = self.at_position
        return out


def make(kind: str, size=None, *, at=None, at_position=None, duration=None, index=0, **params) -> Fault:
    """A fault checked against its kind; :class:`ParameterError` naming the field otherwise."""
    if kind not in KINDS:
        raise ParameterError("kind", kind, "one of " + ", ".join(KINDS))
    k = KINDS[kind]

    def checked(name, q, value):
        try:
            return q.check(value)
        except OutOfSchema as exc:
            raise ParameterError(f"{kind}.{name}", value, exc.expected) from None

    size = k.default_size if size is None else checked("size", k.size, size)
    unknown = set(params) - set(k.params)
    if unknown:
        expected = ", ".join(k.params) if k.params else "no other parameters"
        raise ParameterError(f"{kind}.{sorted(unknown)[0]}", params[sorted(unknown)[0]], expected)
    full = {n: checked(n, q, params.get(n, d)) for n, (q, d) in k.params.items()}
    dur = math.inf if duration is None else float(duration)
    if not (dur > 0):
        raise ParameterError(f"{kind}.duration", duration, "a duration > 0 s (or none: until cleared)")
    for name, v in (("at", at), ("at_position", at_position)):
        if v is not None and not (math.isfinite(v) and v >= 0):
            raise ParameterError(f"{kind}.{name}", v, "a finite number >= 0")
    if at is not None and at_position is not None:
        raise ParameterError(f"{kind}.at_position", at_position, "either at (s) or at_position (m), not both")
    return Fault(kind, float(size), at, at_position, dur, full, index)


class Injector:
    """The faults of one engine: scheduled, on, and cleared; applied between pieces of a block."""

    def __init__(self, engine, seed: int = 0):
        self.eng = engine
        self.seed = seed
        self.faults: list[Fault] = []
        self._saved: dict = {}  # (array name, index) -> the value before any fault touched it
        self._next_index = 0
        self._rngs: dict = {}

    @property
    def idle(self) -> bool:
        return not self.faults

    def add(self, fault: Fault) -> Fault:
        if KINDS[fault.kind].device:
            raise ParameterError("kind", fault.kind, "a fault of the instrument (the device injects its own)")
        fault.index = self._next_index
        self._next_index += 1
        if fault.at is None and fault.at_position is None:
            fault.at = self.eng.time + self.eng.dt  # from the next sample on
        self.faults.append(fault)
        return fault

    def clear(self) -> int:
        """End every fault now, the instrument restored as it was; returns how many there were."""
        n = len(self.faults)
        self.faults.clear()
        self._restore_all()
        self.eng._s.md[MD_DISTURBED] = 0
        return n

    def listing(self) -> list[dict]:
        return [{**f.as_dict(), "on": f.start is not None} for f in self.faults]

    # -- running --------------------------------------------------------------------------------
    def run(self, n: int, out: np.ndarray, step) -> int:
        """Fill ``out`` with ``n`` samples, ``step(m, piece)`` advancing the tick loop, in pieces cut
        where a fault begins or ends; returns the samples done."""
        eng = self.eng
        i = 0
        while i < n:
            t_next = eng.time + eng.dt  # the time of the next sample
            self._begin_and_end(t_next)
            m = self._piece(n - i, t_next)
            self._apply(m, t_next)
            done = step(m, out[i : i + m])
            self._flags(out[i : i + done])
            i += done
            if done != m:
                break
        return i

    def _begin_and_end(self, t: float):
        x = self.eng._s.stg[S_POSITION]
        changed = False
        for f in list(self.faults):
            if f.start is None:
                due = (f.at is not None and t >= f.at - 0.5 * self.eng.dt) or (
                    f.at_position is not None and x >= f.at_position
                )
                if due:
                    f.start = t
                    f.slid_from = x
                    self._begin(f)
                    changed = True
            ended = f.start is not None and t >= f.start + f.duration - 0.5 * self.eng.dt
            if f.kind == "contaminated_patch" and f.start is not None:
                ended = ended or x >= f.slid_from + f.params["width"]  # the stage has left the patch
            if ended:
                self.faults.remove(f)
                changed = True
        if changed:
            self._restore_all()

    def _piece(self, left: int, t: float) -> int:
        """Samples in the next piece: up to the next sample at which a fault begins or ends (in
        time, or in stage position at the stage's fastest), at most :data:`PIECE` while the tip
        wears (its radius follows the distance slid piece by piece)."""
        eng = self.eng
        dt = eng.dt
        stg = eng._s.stg
        x = stg[S_POSITION]
        v_max = max(stg[S_SPEED], stg[S_COMMAND])

        def until(t_event: float) -> int:  # samples before the first one at or after t_event
            return max(1, math.ceil((t_event - t) / dt - 0.5))

        def reach(x_event: float) -> int:  # samples the stage needs at least to get there
            if v_max <= 0.0:
                return left
            return max(1, int((x_event - x) / (v_max * dt)))

        m = left
        for f in self.faults:
            if f.start is None:
                m = min(m, until(f.at) if f.at is not None else reach(f.at_position))
                continue
            if math.isfinite(f.duration):
                m = min(m, until(f.start + f.duration))
            if f.kind == "contaminated_patch":
                m = min(m, reach(f.slid_from + f.params["width"]))
            elif f.kind == "tip_wear":
                m = min(m, PIECE)
        return max(1, m)

    # -- what a fault does to the instrument ----------------------------------------------------
    def _array(self, name: str):
        s, c = self.eng._s, self.eng._c
        return getattr(s, name) if name in s._fields else getattr(c, name)

    def _set(self, name: str, index: int, value: float):
        a = self._array(name)
        key = (name, index)
        if key not in self._saved:
            self._saved[key] = a[index]
        a[index] = value

    def _base(self, name: str, index: int) -> float:
        return self._saved.get((name, index), self._array(name)[index])

    def _restore_all(self):
        for (name, index), v in self._saved.items():
            self._array(name)[index] = v
        self._saved.clear()

    def _begin(self, f: Fault):
        pz = self.eng._s.pz
        if f.kind in ("piezo_creep", "piezo_hysteresis"):
            # switched on from the piezo's present state: nothing jumps
            pz[P_CREEP] = pz[P_U]
            pz[P_PLAY] = pz[P_U]

    def _apply(self, m: int, t: float):
        """The instrument as the faults that are on make it, for the next ``m`` samples."""
        eng = self.eng
        self._restore_all()
        on = [f for f in self.faults if f.start is not None]
        for f in on:
            if KINDS[f.kind].group == "heads":
                self._head(f)
            elif KINDS[f.kind].group == "actuators":
                self._actuator(f)
        contact = eng.contact
        for f in on:
            if KINDS[f.kind].group == "contact":
                contact = self._contact(f, contact)
        if contact is not eng.contact:
            self._set_contact(contact)
        dist_on = any(f.kind in ("adc_over_range", "noise_burst", "mains_pickup") for f in on)
        if dist_on:
            self._disturb(m, t, on)
        eng._s.md[MD_DISTURBED] = 1 if dist_on else 0

    def _head(self, f: Fault):
        head = HV_TRUE_LATERAL if f.head == 0 else HV_TRUE_NORMAL
        if f.kind == "head_power_loss":  # the light, and with it the signal, falls
            self._set("hv", head + HEAD_S, self._base("hv", head + HEAD_S) * (1.0 - f.size))
        elif f.kind == "mirror_past_peak":
            w = self._base("hv", head + HEAD_PEAK)
            self._set("hv", head + HEAD_OFFSET, self._base("hv", head + HEAD_OFFSET) + w + f.size)
        elif f.kind == "drift_step":
            self._set("hv", head + HEAD_OFFSET, self._base("hv", head + HEAD_OFFSET) + f.size)

    def _actuator(self, f: Fault):
        if f.kind == "piezo_end_of_range":
            self._set("st", ST_SURFACE, self._base("st", ST_SURFACE) + f.size)
        elif f.kind == "piezo_creep":
            self._set("pv", PV_CREEP, f.size)
            self._set("pv", PV_CREEP_A, math.exp(-self.eng.dt / f.params["creep_time"]))
        elif f.kind == "piezo_hysteresis":
            self._set("pv", PV_HYST, f.size)
            self._set("pv", PV_HYST_WEIGHT, f.params["weight"])
        elif f.kind == "stage_stall":  # no acceleration, no speed: the stage stands, told what it may
            self._set("sp", STAGE_ACCELERATION, 0.0)
            self.eng._s.stg[S_SPEED] = 0.0

    def _contact(self, f: Fault, contact):
        x = self.eng._s.stg[S_POSITION]
        if f.kind == "tip_wear":
            return contact.with_(R=contact.R + f.size * max(0.0, x - f.slid_from))
        if f.kind == "contaminated_patch":
            return contact.with_(sigma0=contact.sigma0 * f.size, c=contact.c * f.params["c_factor"])
        if f.kind == "film_end":
            return contact.with_(sigma0=f.size, E_star=f.params["modulus"])
        return contact

    def _set_contact(self, contact):
        k = self.eng._c.k
        new = kernel_vector(contact.with_(k_l=k[I_KL]), k[I_FN], k[I_VS], int(k[I_LAW]))
        for i in CONTACT_SLOTS:
            if new[i] != k[i]:
                self._set("k", i, new[i])

    def _disturb(self, m: int, t: float, on: list):
        w = self.eng._w
        if w.dist.shape[1] < m:
            self.eng._w = w = w._replace(dist=np.zeros((2, max(m, 2 * w.dist.shape[1]))))
        dist = w.dist
        dist[:, :m] = 0.0
        times = t + np.arange(m) * self.eng.dt
        hv = self.eng._c.hv
        for f in on:
            row = dist[f.head, :m]
            head = HV_TRUE_LATERAL if f.head == 0 else HV_TRUE_NORMAL
            if f.kind == "adc_over_range":
                row += f.size
            elif f.kind == "mains_pickup":
                w0 = 2.0 * math.pi * f.params["frequency"]
                for h in (1, 3, 5):
                    row += (f.size / h) * np.sin(h * w0 * times)
            elif f.kind == "noise_burst":
                rng = self._rngs.get(f.index)
                if rng is None:
                    rng = self._rngs[f.index] = np.random.default_rng([self.seed, 7919, f.index])
                row += f.size * hv[head + HEAD_S] * rng.standard_normal(m)

    def _flags(self, out: np.ndarray):
        for f in self.faults:
            if f.start is not None and f.kind == "head_power_loss" and 1.0 - f.size < LOW_LIGHT:
                flag = FLAG_LOW_LIGHT_LATERAL if f.head == 0 else FLAG_LOW_LIGHT_NORMAL
                out[:, CH_FLAGS] = (out[:, CH_FLAGS].astype(np.int64) | flag).astype(out.dtype)


def schedule(items, where: str = "[[faults]]") -> list[Fault]:
    """A scene's ``[[faults]]`` tables, checked: each needs ``kind``; ``size``, ``at`` or
    ``at_position``, ``duration`` and the kind's parameters are optional."""
    out = []
    if not isinstance(items, list):
        raise ParameterError(where, items, "an array of tables, each with a kind")
    for i, item in enumerate(items):
        if not isinstance(item, dict) or "kind" not in item:
            raise ParameterError(f"{where}[{i}]", item, "a table with a kind: " + ", ".join(KINDS))
        item = dict(item)
        kind = item.pop("kind")
        when = {"at": item.pop("at", None), "at_position": item.pop("at_position", None)}
        f = make(kind, item.pop("size", None), duration=item.pop("duration", None), index=i, **when, **item)
        if KINDS[kind].device:
            raise ParameterError(f"{where}[{i}].kind", kind, "a fault of the instrument (a scene's schedule)")
        if f.at is None and f.at_position is None:
            raise ParameterError(f"{where}[{i}].at", None, "when it begins: at (s) or at_position (m)")
        out.append(f)
    return out


#: every kind's other parameters by name (one quantity each: a name means one thing in every kind)
PARAMS = {name: q for k in KINDS.values() for name, (q, _) in k.params.items()}


def describe() -> dict:
    """Every kind, for ``describe``: group, description, where it shows, its size and parameters."""
    return {name: k.describe() for name, k in KINDS.items()}


__all__ = ["KINDS", "PARAMS", "Kind", "Fault", "Injector", "make", "schedule", "describe"]
