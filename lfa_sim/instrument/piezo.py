"""The piezo translator and its amplifier: range, a resonance, a slew limit.

Second-order dynamics ``u'' + 2 zeta w u' + w^2 u = w^2 c`` driven by the
command ``c`` held over each sample period (exact zero-order-hold
discretisation, computed once), the speed then limited to ``slew_rate``, and
the extension kept within ``[0, range]`` (an end stop, flagged).  Creep and
hysteresis are available and off by default: creep as a fraction of every
move that follows with time constant ``creep_time``; hysteresis as a play
operator of width ``hysteresis`` (m) mixed in with weight ``hysteresis_weight``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..quantity import quantity
from ._jit import kernel, kernel_inline
from .component import Carried

# state slots
P_U = 0  # extension of the linear part (m)
P_V = 1  # its rate (m/s)
P_CREEP = 2  # creep element (m)
P_PLAY = 3  # play operator (m)
N_PIEZO = 4

# slots of the packed settings (Piezo.pack)
PV_PHI_UU = 0  # exact zero-order-hold step: u+ = phi_uu u + phi_uv v + g_u c
PV_PHI_UV = 1
PV_PHI_VU = 2  # v+ = phi_vu u + phi_vv v + g_v c
PV_PHI_VV = 3
PV_G_U = 4
PV_G_V = 5
PV_SLEW = 6  # slew rate (m/s)
PV_RANGE = 7  # travel (m)
PV_CREEP = 8  # creeping fraction (1)
PV_CREEP_A = 9  # exp(-dt / creep_time) (1)
PV_HYST = 10  # play width (m)
PV_HYST_WEIGHT = 11  # (1)
PV_DT = 12  # sample period (s)
N_PV = 13


@dataclass(frozen=True)
class Piezo:
    #: the linear part's extension (m) and rate (m/s) move within a period; the creep and the play
    #: are left out of the map (its analysis takes neither)
    period_map: ClassVar[Carried] = Carried(
        scales=(1e-8, 1e-6), slots=(P_U, P_V), state="pz", frozen_when_ideal=True
    )
    range: float = quantity(100e-6, "m", 1e-6, 1e-3, "travel of the piezo")
    resonance: float = quantity(2e3, "Hz", 10.0, 1e6, "resonance of the piezo and its load")
    damping: float = quantity(0.4, "1", 0.01, 10.0, "damping ratio zeta of the resonance")
    slew_rate: float = quantity(5e-3, "m/s", 1e-6, 10.0, "largest speed of the amplifier's output")
    creep: float = quantity(0.0, "1", 0.0, 0.5, "fraction of a move that creeps (0: off)")
    creep_time: float = quantity(10.0, "s", 1e-3, 1e4, "time constant of the creep")
    hysteresis: float = quantity(0.0, "m", 0.0, 1e-4, "width of the hysteresis play operator (0: off)")
    hysteresis_weight: float = quantity(0.1, "1", 0.0, 1.0, "weight of the play operator in the output")

    def discretise(self, dt: float) -> np.ndarray:
        """``(phi00, phi01, phi10, phi11, g0, g1)``: exact ZOH step over ``dt`` (s)."""
        w = 2.0 * math.pi * self.resonance
        a = np.array([[0.0, 1.0, 0.0], [-w * w, -2.0 * self.damping * w, w * w], [0.0, 0.0, 0.0]])
        e = expm(a * dt)
        return np.array([e[0, 0], e[0, 1], e[1, 0], e[1, 1], e[0, 2], e[1, 2]])

    def pack(self, dt: float) -> np.ndarray:
        """Everything :func:`piezo_step` needs, in the ``PV_*`` slots."""
        pv = np.empty(N_PV)
        pv[PV_PHI_UU : PV_G_V + 1] = self.discretise(dt)
        pv[PV_SLEW] = self.slew_rate
        pv[PV_RANGE] = self.range
        pv[PV_CREEP] = self.creep
        pv[PV_CREEP_A] = math.exp(-dt / self.creep_time) if self.creep > 0 else 1.0
        pv[PV_HYST] = self.hysteresis
        pv[PV_HYST_WEIGHT] = self.hysteresis_weight
        pv[PV_DT] = dt
        return pv


def expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small matrices)."""
    norm = np.max(np.sum(np.abs(a), axis=1))
    s = max(0, int(math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0)
    b = a / 2.0**s
    out = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for k in range(1, 20):
        term = term @ b / k
        out = out + term
    for _ in range(s):
        out = out @ out
    return out


@kernel_inline
def piezo_step(state, command, pv):
    """Advance the piezo over one sample period; returns ``(extension, at_end_stop)``."""
    u = state[P_U]
    v = state[P_V]
    un = pv[PV_PHI_UU] * u + pv[PV_PHI_UV] * v + pv[PV_G_U] * command
    vn = pv[PV_PHI_VU] * u + pv[PV_PHI_VV] * v + pv[PV_G_V] * command
    slew = pv[PV_SLEW]
    dt = pv[PV_DT]
    if (un - u) > slew * dt:
        un = u + slew * dt
        vn = min(vn, slew)
    elif (un - u) < -slew * dt:
        un = u - slew * dt
        vn = max(vn, -slew)
    state[P_U] = un
    state[P_V] = vn
    return piezo_output(state, pv)


@kernel_inline
def piezo_output(state, pv):
    """Extension (m) with creep and hysteresis, kept on the end stops; ``(u, at_stop)``."""
    u = state[P_U]
    out = u
    if pv[PV_CREEP] > 0.0:  # creep: a fraction follows the linear part with a lag
        a = pv[PV_CREEP_A]
        state[P_CREEP] = a * state[P_CREEP] + (1.0 - a) * u
        out = (1.0 - pv[PV_CREEP]) * u + pv[PV_CREEP] * state[P_CREEP]
    if pv[PV_HYST] > 0.0:  # hysteresis: play operator
        half = 0.5 * pv[PV_HYST]
        if u - state[P_PLAY] > half:
            state[P_PLAY] = u - half
        elif state[P_PLAY] - u > half:
            state[P_PLAY] = u + half
        w = pv[PV_HYST_WEIGHT]
        out = (1.0 - w) * out + w * state[P_PLAY]
    rng = pv[PV_RANGE]
    if out <= 0.0:
        return 0.0, True
    if out >= rng:
        return rng, True
    return out, False


@kernel
def piezo_settle(state, extension):
    """Put the piezo at rest at ``extension`` (m)."""
    state[P_U] = extension
    state[P_V] = 0.0
    state[P_CREEP] = extension
    state[P_PLAY] = extension
