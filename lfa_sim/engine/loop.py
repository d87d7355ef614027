"""The normal-force loop at steady sliding as a linear sampled-data system: the plant's one-period
map from the piezo command to the measured normal force (found by :func:`.linear.loop`), the
digital PI, and what follows from them: the open loop, the margins, the noise the loop leaves,
the step response."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class Loop:
    """The normal-force loop at steady sliding: the plant from the piezo command to the measured
    normal force (a linear map of one period, ``x' = A x + B u``, ``F_n = C x'``, which the next
    period's controller reads) and the digital PI."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    gain: float  # m/N
    integral_time: float  # s
    period_s: float

    def controller(self, z):
        """The PI as the tick loop runs it: u_k = K_p (e_k + I_k + e_k T / T_i), I_k += e_k T / T_i."""
        return self.gain * (1.0 + (self.period_s / self.integral_time) * z / (z - 1.0))

    def plant(self, z):
        n = self.A.shape[0]
        return np.array(
            [(self.C @ np.linalg.solve(zz * np.eye(n) - self.A, self.B)).item() for zz in np.atleast_1d(z)]
        )

    def open_loop(self, f_hz):
        z = np.exp(2j * np.pi * np.asarray(f_hz, dtype=float) * self.period_s)
        return self.controller(z) * self.plant(z)

    def margins(self, f_min: float = 0.01) -> dict:
        """Gain and phase margins, the crossover and the closed loop's -3 dB bandwidth (Hz)."""
        f = np.geomspace(f_min, 0.499 / self.period_s, 4000)
        L = self.open_loop(f)
        mag = np.abs(L)
        phase = np.unwrap(np.angle(L))
        out = {
            "crossover_Hz": None,
            "phase_margin_deg": None,
            "gain_margin_dB": None,
            "phase_crossover_Hz": None,
        }
        down = np.nonzero((mag[:-1] >= 1) & (mag[1:] < 1))[0]
        if down.size:
            i = down[0]
            fc = _interp_log(f, np.log(mag), i, 0.0)
            out["crossover_Hz"] = fc
            out["phase_margin_deg"] = 180.0 + float(np.degrees(np.interp(np.log(fc), np.log(f), phase)))
        # the phase crossover: -180 degrees (mod 360) after the gain crossover
        ph = np.degrees(phase)
        crossings = np.nonzero((ph[:-1] > -180.0) & (ph[1:] <= -180.0))[0]
        if crossings.size:
            i = crossings[0]
            fp = _interp_log(f, ph, i, -180.0)
            out["phase_crossover_Hz"] = fp
            out["gain_margin_dB"] = -20 * float(np.log10(np.interp(np.log(fp), np.log(f), mag)))
        T = np.abs(L / (1 + L))
        bw = np.nonzero(T < 10 ** (-3 / 20) * T[0])[0]
        out["bandwidth_Hz"] = float(f[bw[0]]) if bw.size else None
        return out

    def noise(self, sigma_force: float, n: int = 1 << 14) -> tuple[float, float]:
        """The rms the loop leaves of white noise of ``sigma_force`` (N rms per sample) added to the
        measured normal force (the heads' white noise): ``(on the measured F_n, on the true F_n)``,
        from the sensitivity S = 1/(1+L) and the complementary T = L/(1+L) over the unit circle."""
        f = (np.arange(n) + 0.5) / (2 * n) / self.period_s  # 0 .. Nyquist
        L = self.open_loop(f)
        s2 = np.mean(np.abs(1.0 / (1.0 + L)) ** 2)
        t2 = np.mean(np.abs(L / (1.0 + L)) ** 2)
        return float(sigma_force * math.sqrt(s2)), float(sigma_force * math.sqrt(t2))

    def step(self, n: int) -> np.ndarray:
        """The closed loop's measured-F_n response to a unit setpoint step, sample by sample."""
        x = np.zeros(self.A.shape[0])
        integ = 0.0
        y = np.empty(n)
        fmeas = 0.0
        r = self.period_s / self.integral_time
        for k in range(n):
            e = 1.0 - fmeas
            integ += e * r
            u = self.gain * (e + integ)
            x = self.A @ x + self.B[:, 0] * u
            fmeas = float((self.C @ x).item())
            y[k] = fmeas
        return y


def _interp_log(f, v, i, target):
    lf = np.log(f)
    t = (target - v[i]) / (v[i + 1] - v[i])
    return float(np.exp(lf[i] + t * (lf[i + 1] - lf[i])))
