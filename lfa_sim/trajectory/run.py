"""Trajectories on the sample grid: a run advanced block by block, and ``simulate``.

``simulate`` is the one entry point: it builds the kernel parameters, plans
the cheapest tier whose dropped effects stay below the error target (see
:func:`~lfa_sim.trajectory.plan.plan`), runs the compiled integrator on the
10 kHz output grid, and reports the relative residual of the energy balance of
Eqs. (2)-(3).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from ..errors import ParameterError, SolverError
from ..numerics import dopri, hybrid, kernels, radau, rodas, toolbox
from ..physics import material
from ..physics.parameters import I_FN, I_VS, Parameters, kernel_vector
from .analysis import relative_difference
from .plan import MODELS, _facts, initial_state, plan, regularisation_key, state_scales

#: integrators of the inertial tiers: Radau IIA (order 5, the default) or RODAS4
STIFF_METHODS = ("radau", "rodas")
#: depth (m) from which a tip at the surface lands again when F_n turns positive
LANDING_SEED = 1e-12


@dataclass(frozen=True)
class RunOptions:
    """How a trajectory is run: the tier (``model``), the output grid (Hz), the tolerance (``rtol``;
    None: from ``error_target``), the start (``steady`` perturbed by ``perturbation``, ``rest``,
    or the state ``y0``), the step limit and the stiff method of the inertial tiers."""

    model: str = "auto"
    sample_rate: float = 10e3
    rtol: float | None = None
    error_target: float = 1e-4
    start: str = "steady"
    perturbation: float = 0.01
    y0: object = None
    duration_hint: float = 1.0  # s, for the plan's estimates
    max_steps: int = 50_000_000
    method: str = "radau"


class Trajectory:
    """One run on its sample grid.

    The integrator writes only the tier's state on the grid; the time axis and
    the columns (``spring_extension`` x1 = x - v_s t (m), ``sliding_speed``
    (m/s), ``penetration_depth`` (m), ``lateral_force`` F_l = -k_l x1 (N),
    ``time`` (s)) are made from it on first access and then kept.
    """

    def __init__(self, y, run: Run, speeds, warnings):
        """``y``: the states on the grid that ``run`` wrote; ``speeds``: the quasistatic
        tier's speeds, already solved for (else None)."""
        self._y = y
        self._tier = run.tier
        self._k_l = float(run.p.k_l)
        self._vs = run.drive_speed
        self._rate = run.sample_rate
        self._speeds = speeds
        self.plan = run.plan
        self.energy_residual = run.energy_residual
        self.stats = run.stats_dict()
        self.seconds = run.seconds
        self.warnings = warnings

    @cached_property
    def time(self) -> np.ndarray:
        t = np.arange(self._y.shape[0], dtype=float)
        t /= self._rate  # k / rate exactly, as the integrator's grid
        return t

    @property
    def spring_extension(self) -> np.ndarray:
        return self._y[:, 0]

    @property
    def penetration_depth(self) -> np.ndarray:
        return self._y[:, 1] if self._tier == kernels.QUASISTATIC else self._y[:, 2]

    @cached_property
    def sliding_speed(self) -> np.ndarray:
        if self._speeds is not None:
            return self._speeds
        return self._y[:, 1] + self._vs

    @cached_property
    def lateral_force(self) -> np.ndarray:
        return -self._k_l * self._y[:, 0]


class Run:
    """A trajectory advanced block by block on the sample grid, in bounded memory.

    The state, the step size, the stick/slip mode and the energy quadratures
    carry over from block to block, so a run of an hour costs the memory of
    one block.  The operating point may change between blocks
    (:meth:`set_normal_force`, :meth:`set_drive_speed`): a load drop, a speed
    step.  ``simulate`` is one ``Run`` and one block.
    """

    def __init__(self, p: Parameters, normal_force, drive_speed, options: RunOptions | None = None, **kw):
        """``options`` (or its fields as keywords, :class:`RunOptions`): the tier, the grid, the
        tolerance and the start."""
        o = options if options is not None else RunOptions(**kw)
        model, sample_rate, rtol, error_target = o.model, o.sample_rate, o.rtol, o.error_target
        start, perturbation, y0, method = o.start, o.perturbation, o.y0, o.method
        duration_hint, max_steps = o.duration_hint, o.max_steps
        if model not in MODELS:
            raise ParameterError("model", model, "one of " + ", ".join(MODELS))
        if not (1.0 <= sample_rate <= 1e7):
            raise ParameterError("sample_rate", sample_rate, "a number from 1 to 1e7 Hz")
        self.p = p
        self.sample_rate = float(sample_rate)
        fa = _facts(p, normal_force, drive_speed)
        self.plan = plan(p, normal_force, drive_speed, duration_hint, error_target, model, sample_rate, fa)
        self.tier = kernels.TIER_CODES[self.plan.model]
        self.k = kernel_vector(p, normal_force, drive_speed, material.law(self.plan.law).code)
        if y0 is None:
            y0 = initial_state(p, normal_force, drive_speed, start, perturbation, fa)
        y0 = np.asarray(y0, dtype=float)
        self.n = kernels.SIZE[self.tier]
        ys = {kernels.FULL: y0[:4], kernels.REDUCED: y0[:3], kernels.QUASISTATIC: y0[[0, 2]]}[self.tier]
        self.y = np.concatenate([ys, [0.0, 0.0]])
        self.rtol = rtol if rtol is not None else max(min(error_target * 1e-2, 1e-6), 1e-12)
        if not (1e-14 <= self.rtol <= 0.1):
            raise ParameterError("rtol", self.rtol, "a relative tolerance from 1e-14 to 0.1")
        sc = state_scales(p, normal_force, drive_speed, fa)
        scales = {
            kernels.FULL: [sc["x1"], sc["v"], sc["z"], sc["v"]],
            kernels.REDUCED: [sc["x1"], sc["v"], sc["z"]],
            kernels.QUASISTATIC: [sc["x1"], sc["z"]],
        }[self.tier]
        self.atol = np.array(scales) * self.rtol
        self.speed_scale = float(sc["v"])  # m/s, of the speeds interpolated on the slow manifold
        self.stats = np.zeros(toolbox.N_STATS, dtype=np.int64)
        self.max_steps = max_steps
        if method not in STIFF_METHODS:
            raise ParameterError("method", method, "one of " + ", ".join(STIFF_METHODS))
        self.method = "dopri5" if self.tier == kernels.QUASISTATIC else method
        # the reduced tier with the arctan law switches to the slow manifold in stick
        self.hybrid = (
            self.tier == kernels.REDUCED and material.law(self.plan.law).manifold and method == "radau"
        )
        # what the integrators carry across blocks: the stick/slip mode and the hybrid's phase,
        # the manifold state with its step size, and the step size
        self.carry = np.zeros(toolbox.N_CARRY, np.int64)
        self.carry[toolbox.CARRY_MODE] = kernels.MODE_AUTO
        self.carry[toolbox.CARRY_PHASE] = hybrid.INERTIAL
        self.yq = np.zeros(hybrid.N_YQ)
        self.yq[hybrid.YQ_H] = 1e-6
        self.h = 1e-6 if self.tier == kernels.QUASISTATIC else 1e-7
        self.samples = 0  # index of the last sample delivered; sample 0 is the start
        self.e0 = kernels.mechanical_energy(self.tier, self.y, self.k)
        self.seconds = 0.0  # integrator wall time (s)
        self.largest_depth = float(self.y[1] if self.tier == kernels.QUASISTATIC else self.y[2])
        self.slowest_speed = math.inf  # smallest |x_dot| on the grid so far (m/s); inertial tiers
        self.warnings: list[str] = []

    # -- operating point ---------------------------------------------------
    @property
    def normal_force(self) -> float:
        return float(self.k[I_FN])

    @property
    def drive_speed(self) -> float:
        return float(self.k[I_VS])

    @property
    def time(self) -> float:
        return self.samples / self.sample_rate

    def set_normal_force(self, value):
        """Change ``F_n`` (N) from the next sample on; ``<= 0`` can pull the tip off.

        Out of contact the reduced tier holds the tip at the surface; a
        positive ``F_n`` then lands it again (from a 1 pm seed depth, where
        Eq. 26 draws it in at once).  The quasistatic tier cannot lose
        contact: a massless tip with no friction has no dynamics.
        """
        if not math.isfinite(value):
            raise ParameterError("normal_force", value, "a finite number (N)")
        if self.tier == kernels.QUASISTATIC and value <= 0.0:
            raise ParameterError(
                "normal_force",
                value,
                "> 0 N in the quasistatic tier: losing contact needs the tip's inertia "
                "(model 'reduced' or 'full')",
            )
        self.k[I_FN] = value
        self.carry[toolbox.CARRY_MODE] = kernels.MODE_AUTO
        iz = 1 if self.tier == kernels.QUASISTATIC else 2
        if self.tier != kernels.FULL and value > 0.0 and self.y[iz] <= LANDING_SEED:
            self.y[iz] = LANDING_SEED
            if self.hybrid:
                self.carry[toolbox.CARRY_PHASE] = hybrid.INERTIAL
            self.h = min(self.h, 1e-9)

    def set_drive_speed(self, value):
        if not math.isfinite(value):
            raise ParameterError("drive_speed", value, "a finite number (m/s)")
        # x1 = x - v_s t and x2 = x_dot - v_s are relative to the drive: keep
        # the tip's speed continuous across the step of v_s
        if self.tier != kernels.QUASISTATIC:
            self.y[1] += self.k[I_VS] - value
        self.k[I_VS] = value
        self.carry[toolbox.CARRY_MODE] = kernels.MODE_AUTO

    # -- integration -------------------------------------------------------
    def state(self) -> np.ndarray:
        """The tier's state now (without the quadratures)."""
        return self.y[: self.n].copy()

    def advance(self, n_samples: int, include_start=False):
        """Integrate over the next ``n_samples`` sample periods.

        Returns ``(time, y)``: sample times (s) and the tier's state at them,
        ``y[:, :n]``, column-major (each state's samples contiguous); with
        ``include_start`` the current sample comes first.
        """
        first = self.samples if include_start else self.samples + 1
        y_out = self.advance_states(n_samples, include_start)
        t_out = np.arange(first, first + y_out.shape[0], dtype=float)
        t_out /= self.sample_rate  # k / rate exactly, as the integrators' grid
        return t_out, y_out

    def advance_states(self, n_samples: int, include_start=False, speeds=False) -> np.ndarray:
        """As :meth:`advance`, the states only.  ``speeds``: the quasistatic tier's block has a
        third column, its speeds (m/s), solved for in the same pass (as :meth:`speeds`)."""
        n_samples = int(n_samples)
        if n_samples < 0:
            raise ParameterError("n_samples", n_samples, "a whole number >= 0")
        first = self.samples if include_start else self.samples + 1
        last = self.samples + n_samples
        # the grid t_k = (first + k) / rate, computed the same way inside the
        # integrators: the last sample is exactly the segment's end
        g0 = float(first)
        rate = self.sample_rate
        # column-major: each state's samples contiguous, so the integrators' output loops
        # vectorise and a column (Trajectory.lateral_force, ...) is one contiguous read
        qs_speeds = speeds and self.tier == kernels.QUASISTATIC
        y_out = np.empty((last - first + 1, self.n + (1 if qs_speeds else 0)), order="F")
        t0 = self.samples / self.sample_rate
        t1 = last / self.sample_rate
        k_out = 0
        # (min |x_dot|, max z) over the block: the integrators keep it while writing
        ext = np.array([math.inf, -math.inf])
        scanned = False
        if include_start and self.tier == kernels.QUASISTATIC:
            k_out = 0  # DOPRI5 writes the start sample, its speed with it
        elif include_start:
            y_out[0] = self.y[: self.n]
            k_out = 1
            ext[0], ext[1] = abs(self.y[1] + self.k[I_VS]), self.y[2]
        tick = time.perf_counter()
        if self.tier == kernels.QUASISTATIC:
            # x1 and z to columns 0 and 1, the speeds (if asked) to 2; called for an empty
            # segment too, where it writes the start sample
            r = dopri.dopri_integrate(
                self.y, t0, t1, g0, rate, k_out, y_out, self.k, self.rtol, self.atol, self.n,
                self.h, max(t1 - t0, 0.0), self.max_steps, self.stats, self.carry, 0.0, 1,
                2 if qs_speeds else -1, 0.0, self._speed_tol(), ext,
            )  # fmt: skip
            scanned = True
        elif t1 > t0:
            hmax = t1 - t0
            if self.hybrid:
                r = hybrid.reduced_hybrid(
                    self.y, t0, t1, g0, rate, k_out, y_out, self.k, self.rtol, self.atol, self.h, hmax,
                    self.max_steps, self.stats, self.carry, hybrid.TAU_SWITCH, self.yq, ext,
                )  # fmt: skip
                scanned = True
            elif self.method == "radau":
                r = radau.radau_run(
                    self.tier, self.y, t0, t1, g0, rate, k_out, y_out, self.k, self.rtol, self.atol,
                    self.n, self.h, hmax, self.max_steps, self.stats, ext,
                )  # fmt: skip
                scanned = True
            else:
                r = rodas.rodas_integrate(
                    self.tier, self.y, t0, t1, g0, rate, k_out, y_out, self.k, self.rtol, self.atol,
                    self.n, self.h, hmax, self.max_steps, self.stats,
                )  # fmt: skip
        if self.tier == kernels.QUASISTATIC or t1 > t0:
            status, self.h, k_out = r.status, r.h, r.k_out
            if status != toolbox.OK or k_out != y_out.shape[0]:
                raise SolverError(
                    f"{self.plan.model} integration failed at t = {t0:.6g}..{t1:.6g} s, "
                    f"rtol {self.rtol:g}: {toolbox.STATUS_TEXT.get(status, 'incomplete output')}"
                )
        self.seconds += time.perf_counter() - tick
        self.samples = last
        if y_out.shape[0]:
            if not scanned:
                iz = 1 if self.tier == kernels.QUASISTATIC else 2
                ext[0], ext[1] = kernels.extremes(y_out, iz, self.k[I_VS], self.tier != kernels.QUASISTATIC)
            self.largest_depth = max(self.largest_depth, float(ext[1]))
            self.slowest_speed = min(self.slowest_speed, float(ext[0]))
        return y_out

    def _speed_tol(self) -> float:
        return kernels.SPEED_TOL * self.rtol * self.speed_scale

    def speeds(self, x1, z):
        """The quasistatic tier's speeds (m/s) along ``(x1, z)``: exact wherever they change
        faster than 1e-3 of their tolerance allows a straight line (:func:`kernels.interpolated_speeds`)."""
        out = np.empty(np.size(x1))
        kernels.interpolated_speeds(x1, z, out, 0.0, self.k, self._speed_tol())
        return out

    def columns(self, y_out):
        """``(x1, x_dot, z)`` from a block of the tier's state (m, m/s, m)."""
        x1 = y_out[:, 0]
        if self.tier == kernels.QUASISTATIC:
            z = y_out[:, 1]
            v = self.speeds(x1, z)
        else:
            z = y_out[:, 2]
            v = y_out[:, 1] + self.k[I_VS]
        return x1, v, z

    @property
    def energy_residual(self) -> float:
        """``|W - D - (E - E0)| / |W|``: drive work against stored and dissipated energy."""
        n = self.n
        work = self.y[n]
        diss = self.y[n + 1]
        e1 = kernels.mechanical_energy(self.tier, self.y, self.k)
        return float(abs(work - diss - (e1 - self.e0)) / max(abs(work), 1e-300))

    def stats_dict(self) -> dict:
        return {
            "steps": int(self.stats[0]),
            "rejected": int(self.stats[1]),
            "rhs_evaluations": int(self.stats[2]),
            ("events" if self.tier == kernels.QUASISTATIC else "jacobians"): int(self.stats[3]),
            "rtol": self.rtol,
            "method": self.method,
        }


#: samples a trajectory held in memory may have (simulate returns every one)
MAX_SAMPLES = 5e7


def simulate(p: Parameters, normal_force, drive_speed, duration, **kw) -> Trajectory:
    """Integrate one scene over ``duration`` (s) on the sample grid, from ``t = 0``.

    ``model="auto"`` decides after the fact where the a-priori plan cannot:
    when steady sliding is unstable it runs the quasistatic tier (the
    candidate) and a reduced run at a tolerance ten times tighter than the
    target, measures their difference on the sample grid, and returns the
    quasistatic run only if that measured inertia error is within the
    target.  The plan then reports the measured value.  The keywords are the
    fields of :class:`RunOptions` (``model``, ``sample_rate``, ``rtol``,
    ``error_target``, ``start``, ``perturbation``, ``y0``, ``max_steps``, ``method``).
    """
    o = RunOptions(duration_hint=duration, **kw)
    model, rtol, error_target = o.model, o.rtol, o.error_target
    if not (duration > 0 and math.isfinite(duration)):
        raise ParameterError("duration", duration, "a finite number > 0 s")
    samples = duration * o.sample_rate
    if samples > MAX_SAMPLES:
        raise ParameterError(
            "duration", duration,
            f"at most {MAX_SAMPLES / o.sample_rate:g} s at {o.sample_rate:g} Hz: a trajectory is held in "
            f"memory, {MAX_SAMPLES:.0e} samples (about {MAX_SAMPLES * 64 / 2**30:.0f} GiB) at most; lower "
            "the duration or the sample rate, or step a Run block by block",
        )  # fmt: skip
    if samples < 2:
        raise ParameterError(
            "duration", duration, f"at least two samples: >= {2 / o.sample_rate:g} s at {o.sample_rate:g} Hz"
        )
    if model not in MODELS:
        raise ParameterError("model", model, "one of " + ", ".join(MODELS))
    if not (error_target > 0 and math.isfinite(error_target)):
        raise ParameterError("error_target", error_target, "a finite number > 0")
    args = (p, normal_force, drive_speed, duration)
    if model != "auto":
        return _simulate_tier(*args, o)
    pl = plan(p, normal_force, drive_speed, duration, error_target, "auto", o.sample_rate)
    if pl.model == "quasistatic" or pl.stable:
        return _simulate_tier(*args, replace(o, model=pl.model))
    candidate = _simulate_tier(*args, replace(o, model="quasistatic"))
    check_rtol = min(rtol if rtol is not None else 1.0, max(min(error_target * 0.1, 1e-6), 1e-12))
    reduced = _simulate_tier(*args, replace(o, model="reduced", rtol=check_rtol))
    measured = max(
        relative_difference(candidate.lateral_force, reduced.lateral_force),
        relative_difference(candidate.penetration_depth, reduced.penetration_depth),
    )
    chosen = candidate if measured <= error_target else reduced
    chosen.plan.dropped = dict(chosen.plan.dropped)
    if chosen is candidate:
        chosen.plan.dropped["tangential inertia"] = measured
        chosen.plan.reasons.append(
            f"measured against a reduced run at rtol {check_rtol:g}: inertia costs {measured:.2g} "
            f"<= target {error_target:g}"
        )
    else:
        chosen.plan.reasons.append(
            f"measured against the quasistatic tier: dropping inertia would cost {measured:.2g} "
            f"> target {error_target:g}"
        )
    chosen.plan.error_target = error_target
    chosen.seconds = candidate.seconds + reduced.seconds
    return chosen


def _simulate_tier(p, normal_force, drive_speed, duration, o: RunOptions) -> Trajectory:
    run = Run(p, normal_force, drive_speed, o)
    sample_rate = run.sample_rate
    n_out = int(math.floor(duration * sample_rate + 1e-9))
    y_out = run.advance_states(n_out, include_start=True, speeds=True)
    speeds = None
    if run.tier == kernels.QUASISTATIC:
        speeds = y_out[:, 2]  # solved for with the states (advance_states)
        y_out = y_out[:, :2]
    from ..physics.parameters import domain_warnings

    pl = run.plan
    if pl.law != p.law:
        # a posteriori: the regularised stress at the slowest speed that occurred
        v_min = run.slowest_speed
        key = regularisation_key(p.law, pl.law)
        pl.dropped[key] = min(1.0, (4 / math.pi**2) * p.crossover_speed / max(v_min, 1e-300))
    return Trajectory(
        y_out, run, speeds, domain_warnings(p, run.largest_depth, what="largest penetration depth")
    )


__all__ = ["Run", "RunOptions", "Trajectory", "simulate", "STIFF_METHODS"]
