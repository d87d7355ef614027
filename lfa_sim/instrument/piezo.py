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

import numpy as np

from ._jit import kernel

# state slots
P_U = 0  # extension of the linear part (m)
P_V = 1  # its rate (m/s)
P_CREEP = 2  # creep element (m)
P_PLAY = 3  # play operator (m)
N_PIEZO = 4


@dataclass(frozen=True)
class Piezo:
    range: float = 100e-6  # m
    resonance: float = 2e3  # Hz
    damping: float = 0.4  # zeta (1)
    slew_rate: float = 5e-3  # m/s
    creep: float = 0.0  # fraction that creeps (1); 0 = off
    creep_time: float = 10.0  # s
    hysteresis: float = 0.0  # play width (m); 0 = off
    hysteresis_weight: float = 0.1  # (1)

    def discretise(self, dt: float) -> np.ndarray:
        """``(phi00, phi01, phi10, phi11, g0, g1)``: exact ZOH step over ``dt`` (s)."""
        w = 2.0 * math.pi * self.resonance
        a = np.array([[0.0, 1.0, 0.0], [-w * w, -2.0 * self.damping * w, w * w], [0.0, 0.0, 0.0]])
        e = expm(a * dt)
        return np.array([e[0, 0], e[0, 1], e[1, 0], e[1, 1], e[0, 2], e[1, 2]])

    def vector(self, dt: float) -> np.ndarray:
        """Everything :func:`piezo_step` needs, packed."""
        d = self.discretise(dt)
        creep_a = math.exp(-dt / self.creep_time) if self.creep > 0 else 1.0
        extra = [self.slew_rate, self.range, self.creep, creep_a, self.hysteresis, self.hysteresis_weight, dt]
        return np.concatenate([d, extra])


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


@kernel
def piezo_step(state, command, pv):
    """Advance the piezo over one sample period; returns ``(extension, at_end_stop)``."""
    u = state[P_U]
    v = state[P_V]
    un = pv[0] * u + pv[1] * v + pv[4] * command
    vn = pv[2] * u + pv[3] * v + pv[5] * command
    slew = pv[6]
    dt = pv[12]
    if (un - u) > slew * dt:
        un = u + slew * dt
        vn = min(vn, slew)
    elif (un - u) < -slew * dt:
        un = u - slew * dt
        vn = max(vn, -slew)
    state[P_U] = un
    state[P_V] = vn
    return piezo_output(state, pv)


@kernel
def piezo_output(state, pv):
    """Extension (m) with creep and hysteresis, kept on the end stops; ``(u, at_stop)``."""
    u = state[P_U]
    out = u
    if pv[8] > 0.0:  # creep: a fraction follows the linear part with a lag
        state[P_CREEP] = pv[9] * state[P_CREEP] + (1.0 - pv[9]) * u
        out = (1.0 - pv[8]) * u + pv[8] * state[P_CREEP]
    if pv[10] > 0.0:  # hysteresis: play operator
        half = 0.5 * pv[10]
        if u - state[P_PLAY] > half:
            state[P_PLAY] = u - half
        elif state[P_PLAY] - u > half:
            state[P_PLAY] = u + half
        out = (1.0 - pv[11]) * out + pv[11] * state[P_PLAY]
    rng = pv[7]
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
