"""``lfa-sim bench work-precision``: speed against error, side by side with scipy.

Every method integrates the same scene; its output on the 10 kHz grid is
compared with a reference solved by an independent method (scipy's Radau on
the compiled right-hand side and Jacobian of Eq. 26, at rtol 1e-12).  The
error of a run is the largest deviation of F_l and z from the reference,
each relative to the reference's range.  Time is the median of repeated runs
(compile time excluded, reported separately).
"""

from __future__ import annotations

import hashlib
import json
import os
import time

import numpy as np

from ..errors import SolverError
from ..numerics.reference import radau_reference
from ..physics import material, stability
from ..physics.parameters import Parameters, kernel_vector
from ..trajectory import initial_state, simulate, state_scales

ERRORS = (1e-3, 1e-5, 1e-7)
TARGET = 100.0  # the speed-up asked for at each error


def error_key(error: float) -> str:
    """``1e-05`` -> ``"1e-5"``: the keys of ``speedup_at_error``."""
    mantissa, exponent = f"{error:e}".split("e")
    m = mantissa.rstrip("0").rstrip(".")
    return f"{m}e{int(exponent)}"


def output_floor_times(n_samples: int, repeats: int = 11) -> list[float]:
    """``repeats`` times (s) to allocate and write ``n_samples`` x 3 doubles: what returning the
    states on the grid costs any method, the integration aside."""

    def write():
        y = np.empty((n_samples, 3))
        y[:] = 0.0
        return y

    return _times(write, repeats)[0]


def output_floor(n_samples: int, repeats: int = 11) -> float:
    """The median of :func:`output_floor_times` (s)."""
    return float(np.median(output_floor_times(n_samples, repeats)))


def scenes(quick: bool):
    """``(name, parameters, F_n (N), v_s (m/s), duration (s), start)`` of each scene.

    The true-stick scene starts as an experiment does, with the tip landed
    and at rest and the spring relaxed: the spring then loads while the tip
    stands (the arctan law at its stiffest, speeds near ``v_c``).  The
    others start from steady sliding, perturbed by 1%.
    """
    dur = 0.5 if quick else 20.0
    p = Parameters()
    out = [(f"fig10 {v * 1e6:g} um/s", p, 7.2e-3, v, dur, "steady") for v in (40e-6, 20e-6, 10e-6)]
    out.append(("true stick", Parameters(k_l=7.0), 150e-3, 1e-6, dur, "rest"))
    fb, _ = stability.stability_boundary(p, [28e-6])
    out.append(("1% above boundary", p, float(fb[0]) * 1.01, 28e-6, dur, "steady"))
    if quick:
        out = [out[0], out[3], out[4]]
    return out


def user_rhs_factory(p: Parameters, fn, vs):
    """Eq. (26) with the arctan law, written in numpy as a user would."""
    a = 0.5 * np.pi / p.crossover_speed
    z0 = float(p.z0)

    def f(t, y):
        x1, x2, z = y
        v = x2 + vs
        s = (2 / np.pi) * p.sigma0 * np.arctan(a * v) + p.eta * v / p.L
        area = 4 / 3 * np.sqrt(2 * p.R) * z**1.5 + p.c * 2 * np.pi * p.R * z
        return np.array(
            [
                x2,
                (-p.k_l * x1 - s * area) / p.m,
                -v * (1 - z0 / z) + p.L / p.eta * (fn / (2 * np.pi * p.R * z) - p.sigma0),
            ]
        )

    def jac(t, y):
        x1, x2, z = y
        v = x2 + vs
        s = (2 / np.pi) * p.sigma0 * np.arctan(a * v) + p.eta * v / p.L
        ds = (2 / np.pi) * p.sigma0 * a / (1 + (a * v) ** 2) + p.eta / p.L
        area = 4 / 3 * np.sqrt(2 * p.R) * z**1.5 + p.c * 2 * np.pi * p.R * z
        darea = 2 * np.sqrt(2 * p.R) * np.sqrt(z) + p.c * 2 * np.pi * p.R
        return np.array(
            [
                [0, 1, 0],
                [-p.k_l / p.m, -ds * area / p.m, -s * darea / p.m],
                [0, -(1 - z0 / z), -v * z0 / z**2 - p.L / p.eta * fn / (2 * np.pi * p.R * z**2)],
            ]
        )

    return f, jac


def _cache_dir():
    d = os.environ.get("LFA_SIM_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "lfa-sim"))
    os.makedirs(d, exist_ok=True)
    return d


def reference(p, fn, vs, duration, t_out, y0):
    """``(F_l, z)`` of the reference at ``t_out``: Radau at rtol 1e-12, cached on disk."""
    key = hashlib.sha256(
        json.dumps([p.as_dict(), fn, vs, duration, t_out.size, list(y0)]).encode()
    ).hexdigest()[:16]
    path = os.path.join(_cache_dir(), f"ref-{key}.npy")
    if os.path.exists(path):
        return np.load(path)
    sc = state_scales(p, fn, vs)
    atol = np.array([sc["x1"], sc["v"], sc["z"]]) * 1e-12
    y = radau_reference(kernel_vector(p, fn, vs, material.ARCTAN), y0, duration, t_out, 1e-12, atol)
    out = np.vstack([-p.k_l * y[0], y[2]])
    np.save(path, out)
    return out


def error_of(fl, z, ref):
    e1 = np.max(np.abs(fl - ref[0])) / np.ptp(ref[0])
    e2 = np.max(np.abs(z - ref[1])) / np.ptp(ref[1])
    return float(max(e1, e2))


def _times(fn, repeats):
    """``(times, out)``: the wall time (s) of each of ``repeats`` calls of ``fn``, and its last result."""
    times = []
    out = None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return times, out


def _median_time(fn, repeats):
    times, out = _times(fn, repeats)
    return float(np.median(times)), out


def scipy_time(fun, y0, dur, t_out, method, tol, atol, jac=None):
    """``(seconds, solution)`` of scipy's ``solve_ivp``: the median of 3 runs, or one run if it
    takes over a second."""
    from scipy.integrate import solve_ivp

    kw = {"jac": jac} if jac is not None else {}
    times = []
    sol = None
    while len(times) < 3:
        t = time.perf_counter()
        sol = solve_ivp(fun, (0, dur), y0, method=method, rtol=tol, atol=atol, t_eval=t_out, **kw)
        times.append(time.perf_counter() - t)
        if times[0] > 1.0:
            break
    return float(np.median(times)), sol


def _lfa_sim_runs(sc, ref, tols, reps, progress):
    """Every lfa-sim tier at every tolerance on one scene: ``(method, rtol, error, seconds)``."""
    name, p, fn, vs, dur, y0 = sc
    out = []
    for model in ("reduced", "full", "quasistatic"):
        for tol in tols:
            try:
                sec, tr = _median_time(
                    lambda model=model, tol=tol: simulate(p, fn, vs, dur, model=model, rtol=tol, y0=y0), reps
                )
            except (SolverError, FloatingPointError) as exc:  # a failure at a loose tolerance: a data point
                progress(f"  lfa-sim {model} rtol {tol:g}: failed ({exc})")
                continue
            out.append((f"lfa-sim {model}", tol, error_of(tr.lateral_force, tr.penetration_depth, ref), sec))
    return out


def _scipy_runs(sc, ref, t_out, tols, quick, progress):
    """scipy's Radau, BDF and LSODA at every tolerance on one scene: ``(method, rtol, error, seconds)``."""
    name, p, fn, vs, dur, y0 = sc
    f, jac = user_rhs_factory(p, fn, vs)
    scl = state_scales(p, fn, vs)
    scales = np.array([scl["x1"], scl["v"], scl["z"]])
    out = []
    for method in ("Radau", "BDF", "LSODA"):
        for tol in tols:
            j = jac if method in ("Radau", "BDF") else None
            sec, sol = scipy_time(f, y0[:3], dur, t_out, method, tol, scales * tol, j)
            if sol.status != 0 or sol.y.shape[1] != t_out.size:
                progress(f"  scipy {method} rtol {tol:g}: failed ({sol.message})")
                continue
            err = error_of(-p.k_l * sol.y[0], sol.y[2], ref)
            out.append((f"scipy {method}", tol, err, sec))
            progress(f"  scipy {method} rtol {tol:g}: error {err:.2e} in {sec:.2f} s")
            if sec > (20 if quick else 300):
                break
    return out


def _speedups(runs, floor) -> dict:
    """Per error of :data:`ERRORS`: the fastest run of each side within it, their ratio, the bound."""
    out = {}
    for target in ERRORS:
        ours = min((s for m, _, e, s in runs if m.startswith("lfa-sim") and e <= target), default=None)
        theirs = min((s for m, _, e, s in runs if m.startswith("scipy") and e <= target), default=None)
        out[error_key(target)] = {
            "lfa_sim_s": ours,
            "scipy_s": theirs,
            "speedup": (theirs / ours) if ours and theirs else None,
            # no method can beat scipy by more than this: it would still write the output
            "bound": (theirs / floor) if theirs else None,
            # and how far lfa-sim is from that floor itself
            "over_floor": (ours / floor) if ours else None,
        }
    return out


def run(quick=False, progress=print):
    t0 = time.perf_counter()
    simulate(Parameters(), 7.2e-3, 28e-6, 0.01, model="reduced")
    simulate(Parameters(), 7.2e-3, 28e-6, 0.01, model="quasistatic")
    simulate(Parameters(), 7.2e-3, 28e-6, 0.01, model="full")
    compile_s = time.perf_counter() - t0
    # half decades: the speed-up at an error is that of the fastest run of each side within it,
    # so both curves are sampled on the same fine grid
    half = [a * 10.0**-e for e in range(3, 12) for a in (1.0, 0.3)]
    lfa_tols = [1e-3, 1e-5, 1e-7, 1e-9] if quick else [t for t in half if t >= 1e-11]
    sp_tols = [1e-3, 1e-5, 1e-7] if quick else [t for t in half if t >= 1e-9]
    reps = 11  # lfa-sim runs take milliseconds: the median of 11
    rows = []
    summary = {}
    floors = {}
    for name, p, fn, vs, dur, start in scenes(quick):
        progress(f"scene {name}: reference ...")
        y0 = initial_state(p, fn, vs, start=start)
        t_out = np.arange(int(round(dur * 1e4)) + 1) / 1e4
        ref = reference(p, fn, vs, dur, t_out, y0)
        sc = (name, p, fn, vs, dur, y0)
        # the floor just before and just after lfa-sim's runs, the median of both: a fresh block
        # of output costs page faults or not as the allocator's state goes, and that drifts
        floor_times = output_floor_times(t_out.size)
        runs = _lfa_sim_runs(sc, ref, lfa_tols, reps, progress)
        floors[name] = float(np.median(floor_times + output_floor_times(t_out.size)))
        runs += _scipy_runs(sc, ref, t_out, sp_tols, quick, progress)
        rows += [{"scene": name, "method": m, "rtol": t, "error": e, "seconds": s} for m, t, e, s in runs]
        summary[name] = _speedups(runs, floors[name])
        progress(
            f"  {name}: "
            + ", ".join(
                f"{k}: {v['speedup']:.0f}x" if v["speedup"] else f"{k}: n/a" for k, v in summary[name].items()
            )
        )
    speedup, reachable = {}, {}
    for target in ERRORS:
        per = [summary[s][error_key(target)] for s in summary]
        known = [v["speedup"] for v in per if v["speedup"] is not None]
        speedup[error_key(target)] = min(known) if known else None
        # the scenes where the target is possible at all: output alone leaves room for it
        room = [v["speedup"] for v in per if v["speedup"] is not None and v["bound"] >= TARGET]
        reachable[error_key(target)] = min(room) if room else None
    return {
        "speedup_at_error": speedup,
        "speedup_at_error_where_reachable": reachable,
        "target": TARGET,
        "output_floor_s": floors,
        "per_scene": summary,
        "runs": rows,
        "compile_seconds": compile_s,
        "quick": quick,
        "repeats_lfa_sim": reps,
        "repeats_scipy": "3, or 1 when a run takes over 1 s",
    }


def _colour(method: str, methods: list) -> str:
    return f"C{methods.index(method) % 10}"


def plot(result, path):
    from ..outputs.plots import pyplot

    plt = pyplot()
    scenes_ = sorted({r["scene"] for r in result["runs"]})
    # a method keeps its colour in every panel, whichever methods failed there
    methods_all = sorted({r["method"] for r in result["runs"]})
    fig, axes = plt.subplots(1, len(scenes_), figsize=(4.2 * len(scenes_), 3.8), dpi=110, squeeze=False)
    for ax, s in zip(axes[0], scenes_):
        methods = sorted({r["method"] for r in result["runs"] if r["scene"] == s})
        for m in methods:
            pts = sorted(
                (r["error"], r["seconds"]) for r in result["runs"] if r["scene"] == s and r["method"] == m
            )
            e, t = zip(*pts)
            style = "o-" if m.startswith("lfa") else "s--"
            ax.loglog(e, t, style, label=m, ms=4, color=_colour(m, methods_all))
        ax.set_xlabel("error (relative to range)")
        ax.set_ylabel("time (s)")
        ax.set_title(s, fontsize=9)
        ax.grid(True, which="major", alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


__all__ = ["run", "plot", "scenes", "reference", "error_of", "user_rhs_factory", "ERRORS", "TARGET"]
