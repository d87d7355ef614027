"""A velocity step fitted with a classical rate-and-state law, as a friction lab fits one.

Independent of the simulator (the scripts never import it): the spring-slider without
inertia, written from the equations,

    mu = mu_1 + (k / F_n) ((x_lp(t) - x_lp(t_0)) - (x(t) - x(t_0)))      (the spring)
    v  = v_1 exp((mu - mu_1 - b ln(v_1 theta / D_c)) / a)               (the law, about v_1)
    theta' = 1 - v theta / D_c            (aging)    or   -(v theta / D_c) ln(v theta / D_c) (slip)

started in steady sliding at the speed v_1 before the step (``theta = D_c / v_1``), driven by
the load point's measured position ``x_lp(t)``, and solved by scipy's LSODA.  The fit
(scipy's ``least_squares``) takes ``(a, b, D_c, k, mu_1)``, and if asked a linear drift of the
force channel's zero: ``k`` is the stiffness between load point and contact (the
machine's), fitted as friction labs fit it, from the elastic rise right after the step.  SI
units throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import least_squares

LAWS = ("aging", "slip")


@dataclass
class Step:
    """One recorded velocity step (SI): times, the measured mu, the load point's positions,
    the normal force, and the speeds before and after."""

    t: np.ndarray  # s
    mu: np.ndarray  # 1
    x_lp: np.ndarray  # m
    fn: float  # N
    v_1: float  # m/s
    v_2: float  # m/s


@dataclass
class Fit:
    """The fitted values (SI), their standard errors, and how well the law fits."""

    a: float
    b: float
    d_c: float  # m
    k: float  # N/m
    mu_1: float
    drift: float  # 1/s, of the friction coefficient's zero
    errors: dict  # one standard error per value, from the Jacobian of the fit
    residual_rms: float  # rms of data - fit, in mu
    residual_relative: float  # that over the step's direct effect |a ln(v_2 / v_1)|
    law: str
    v_1: float  # m/s
    v_2: float  # m/s
    time: np.ndarray  # s, the fitted samples
    mu: np.ndarray  # the data
    mu_fit: np.ndarray  # the fit
    success: bool
    message: str
    flags: list = field(default_factory=list)  # why the values do not describe the contact (the caller's)


def model(step: Step, law, a, b, d_c, k, mu_1):
    """mu at the step's times for its load point's positions."""
    t = np.asarray(step.t, float)
    x_lp = np.asarray(step.x_lp, float)
    v_1 = step.v_1
    kf = k / step.fn
    lx = x_lp - x_lp[0]

    def rhs(tt, y):
        x, lth = y  # slider displacement (m), ln(v_1 theta / D_c)
        lth = min(max(lth, -300.0), 300.0)  # far outside any fit: keeps a wild trial finite
        mu = mu_1 + kf * (np.interp(tt, t, lx) - x)
        lv = min((mu - mu_1 - b * lth) / a, 300.0)
        v = v_1 * math.exp(lv)
        om = math.exp(lv + lth)  # v theta / D_c
        if law == "aging":
            dlth = (1.0 - om) * v_1 / (d_c * math.exp(lth))
        else:
            dlth = -om * (lv + lth) * v_1 / (d_c * math.exp(lth))
        return [v, dlth]

    with np.errstate(all="ignore"):
        sol = solve_ivp(
            rhs, (t[0], t[-1]), [0.0, 0.0], method="LSODA", t_eval=t, rtol=1e-8, atol=[1e-13, 1e-9]
        )
    if not sol.success or sol.y.shape[1] != t.size:
        return np.full(t.size, np.nan)
    return mu_1 + kf * (lx - sol.y[0])


def fit_step(step: Step, law="aging", k_guess=137.0, fit_k=True, drift=False, d_c_guess=None) -> Fit:
    """Fit one velocity step: its ``mu`` (measured F_l / F_n) against its load point ``x_lp``.

    The record starts in steady sliding at ``v_1`` (m/s) and the load point steps to ``v_2``
    within it.  The best of a few starting values of ``D_c`` starts the fit.  ``fit_k=False``
    holds the stiffness at ``k_guess`` (a calibrated instrument's); ``drift=True`` fits a
    linear drift of the zero too (it trades off against ``D_c`` on slow steps).
    """
    if law not in LAWS:
        raise ValueError(f"law = {law!r}: one of {', '.join(LAWS)}")
    t = np.asarray(step.t, float)
    mu = np.asarray(step.mu, float)
    x_lp = np.asarray(step.x_lp, float)
    v_1, v_2 = step.v_1, step.v_2
    n0 = max(3, int(0.05 * t.size))
    mu_1 = float(np.mean(mu[:n0]))
    mu_2 = float(np.mean(mu[-max(3, int(0.1 * t.size)) :]))
    r = math.log(v_2 / v_1)
    amb = (mu_2 - mu_1) / r  # a - b from the steady levels
    jump = float(np.max(mu - mu_1)) if r > 0 else float(np.min(mu - mu_1))
    a0 = max(abs(jump / r), 1e-4)
    b0 = max(a0 - amb, 1e-5)
    slip = abs(x_lp[-1] - x_lp[0])
    dcs = [d_c_guess] if d_c_guess else [slip / 300, slip / 100, slip / 30, slip / 10]

    tc = t - 0.5 * (t[0] + t[-1])
    span = max(t[-1] - t[0], 1e-9)

    free = [True, True, True, fit_k, True, drift]

    def full(xf):
        x = np.array([math.log(a0), math.log(b0), 0.0, math.log(k_guess), mu_1, 0.0])
        x[np.array(free)] = xf
        return x

    def resid_full(x):
        a, b, d_c, k = np.exp(x[:4])
        m = model(step, law, a, b, d_c, k, x[4]) + x[5] * tc
        return np.where(np.isfinite(m), m - mu, 1.0)

    def resid(xf):
        return resid_full(full(xf))

    # the start: the best of a few D_c (one solve each), then the fit from there
    starts = [
        np.array([math.log(a0), math.log(b0), math.log(dc0), math.log(k_guess), mu_1, 0.0]) for dc0 in dcs
    ]
    x0 = min(starts, key=lambda x: float(np.sum(resid_full(x) ** 2)))[np.array(free)]
    try:
        scale = np.array([1, 1, 1, 1, abs(a0), abs(a0) / span])[np.array(free)]
        # bounds a friction law can take: a, b within (1e-6, 1), D_c within 1 nm .. the slip
        # recorded, k within a decade of its start
        ln = math.log
        lo = np.array([ln(1e-6), ln(1e-6), ln(1e-9), ln(k_guess / 10), -np.inf, -np.inf])
        hi = np.array([0.0, 0.0, math.log(max(slip, 2e-9)), math.log(k_guess * 10), np.inf, np.inf])
        keep = np.array(free)
        x0 = np.clip(x0, lo[keep] + 1e-9, hi[keep] - 1e-9)
        res = least_squares(
            resid, x0, x_scale=scale, diff_step=1e-6, max_nfev=300, bounds=(lo[keep], hi[keep])
        )
    except (ValueError, FloatingPointError) as exc:  # the trial left the law's domain
        raise RuntimeError(f"the fit failed: {exc}") from None
    xs = full(res.x)
    a, b, d_c, k = np.exp(xs[:4])
    mu_fit = mu + res.fun
    dof = max(1, t.size - res.x.size)
    s2 = float(np.sum(res.fun**2)) / dof
    se = np.zeros(6)
    try:
        cov = np.linalg.inv(res.jac.T @ res.jac) * s2
        se[np.array(free)] = np.sqrt(np.diag(cov))
    except np.linalg.LinAlgError:
        se[:] = np.nan
    vals = [a, b, d_c, k]
    errors = {name: float(vals[i] * se[i]) for i, name in enumerate(("a", "b", "d_c", "k"))}
    errors["mu_1"] = float(se[4])
    rms = float(np.sqrt(np.mean(res.fun**2)))
    return Fit(
        a=float(a), b=float(b), d_c=float(d_c), k=float(k), mu_1=float(xs[4]), drift=float(xs[5]),
        errors=errors,
        residual_rms=rms, residual_relative=rms / abs(a * r), law=law, v_1=v_1, v_2=v_2, time=t, mu=mu,
        mu_fit=mu_fit, success=bool(res.success), message=str(res.message),
    )  # fmt: skip


def decimate(x, n: int):
    """Means over consecutive groups of ``n`` samples (the last partial group dropped)."""
    x = np.asarray(x, float)
    m = x.size // n
    return x[: m * n].reshape(m, n).mean(axis=1)
