"""``lfa-sim bench realtime``: the instrument against the wall clock, and its memory."""

from __future__ import annotations

import time

import numpy as np


def realtime(scene_name="fig6", duration=3600.0, chunk=60.0, progress=print):
    """The instrument against the wall clock: ``duration`` s of a scene, timed per ``chunk``.

    Returns the median real-time factor over the chunks (noise and the
    finite-bandwidth loop on, as the scene says), and the memory held at the
    start and the end of the run (resident set size and Python allocations).
    The stage's travel is made long enough for it to slide throughout: at the
    scene's 10 mm the fig6 stage reaches its end after 357 s and stands, and a
    standing instrument is cheaper (about 1.0 contact steps per sample against
    1.26 sliding), so an hour would mostly measure it parked.
    """
    import resource
    import tracemalloc

    from ..config import scenes, schema

    sc = scenes.load(scene_name)
    need = 1.2 * duration * sc.drive_speed + 1e-3
    travel = min(need, schema.VALUES["stage.travel"].quantity.high)
    sc = scenes.with_overrides(sc, [f"stage.travel={travel!r}"])
    eng = sc.engine()
    compile_s = eng.warm_up()
    rate = eng.sample_rate
    n_chunks = max(1, int(round(duration / chunk)))
    factors = []
    tracemalloc.start()
    mem = []
    for i in range(n_chunks):
        t = time.perf_counter()
        for _ in range(int(round(chunk))):
            eng.advance(int(round(rate)))
        factors.append(chunk / (time.perf_counter() - t))
        mem.append(tracemalloc.get_traced_memory()[0])
        if i % 10 == 9 or i == n_chunks - 1:
            progress(f"  {(i + 1) * chunk:.0f} s simulated: {np.median(factors):.0f}x real time")
    tracemalloc.stop()
    rss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {
        "scene": scene_name,
        "simulated_seconds": n_chunks * chunk,
        "realtime_factor_median": float(np.median(factors)),
        "realtime_factor_min": float(np.min(factors)),
        "realtime_factor_max": float(np.max(factors)),
        "python_memory_first_chunk_bytes": int(mem[0]),
        "python_memory_last_chunk_bytes": int(mem[-1]),
        "max_rss_bytes": int(rss_kb) * 1024,
        "compile_seconds": compile_s,
        "steps_per_sample": eng.steps_per_sample,
        "stage_travel_m": travel,
        "slid_throughout": need <= travel,
    }


def against_lsoda(scene_name="fig6", seconds=20.0, repeats=5, progress=print) -> dict:
    """The whole instrument against a user's scipy script, side by side in one run: ``seconds``
    of the scene through the tick loop (noise, loop, DAQ at its rate), and scipy's LSODA (rtol
    1e-6, a numpy right-hand side, as the work-precision bench's baseline) on the bare Eq. (26)
    of the same contact and operating point over the same time, from steady sliding perturbed by
    1%.  Medians of ``repeats``, the two in turn (``ratio_range``: the ratio in each turn); the
    ratio holds across hosts where absolute speeds do not.
    None for a rate-and-state scene (no Eq. (26) to solve)."""
    from ..config import scenes
    from ..physics import rate_state
    from ..trajectory import initial_state, state_scales
    from .workprecision import scipy_time, user_rhs_factory

    sc = scenes.load(scene_name)
    if rate_state.is_rate_state(sc.contact.law):
        return None  # Eq. (26) is the ploughing contact's: nothing to compare with
    p, fn, vs = sc.contact, sc.normal_force, sc.drive_speed
    f, _jac = user_rhs_factory(p, fn, vs)
    y0 = initial_state(p, fn, vs, start="steady")
    scl = state_scales(p, fn, vs)
    atol = np.array([scl["x1"], scl["v"], scl["z"]]) * 1e-6
    t_out = np.arange(int(round(seconds * 1e4)) + 1) / 1e4
    inst, lsoda = [], []
    ticks = 0
    for _ in range(repeats):  # in turn, so that both see the machine in the same state
        eng = sc.engine()
        eng.warm_up()
        t = time.perf_counter()
        for _block in eng.run(seconds):
            pass
        inst.append(time.perf_counter() - t)
        ticks = eng.samples
        sec, sol = scipy_time(f, y0[:3], seconds, t_out, "LSODA", 1e-6, atol)
        lsoda.append(sec)
    r = [b / a for a, b in zip(inst, lsoda)]
    progress(f"  instrument {np.median(inst):.3f} s, LSODA on Eq. (26) {np.median(lsoda):.3f} s")
    return {
        "seconds": seconds,
        "instrument_s": float(np.median(inst)),
        "lsoda_s": float(np.median(lsoda)),
        "ratio": float(np.median(lsoda) / np.median(inst)),
        "ratio_range": [float(min(r)), float(max(r))],
        "ns_per_tick": float(np.median(inst) / max(ticks, 1) * 1e9),
        "lsoda_status": int(sol.status),
    }


def breakdown(scene_name="fig6", seconds=4.0, start=6.0, repeats=5) -> dict:
    """Where a tick's time goes, and the contact's steps per sample by phase.

    Runs ``start`` s of the scene, then records ``seconds`` s tick by tick (the contact's inputs
    and state before each period, and its steps and rejections over it), then times, medians
    of ``repeats``: the same periods through the whole tick loop, through the tick loop without
    noise, through the contact stepper alone (replayed from the record), and the heads' noise
    for them drawn alone.  A period is "stick" when the tip slides slower than the stage drives
    (the spring loads), "slip" otherwise.
    """
    from ..config import scenes, schema
    from ..engine.layout import E_H, N_CH, ST_RTOL
    from ..engine.ticks import advance, contact_tier, quiet_noise, replay_contact
    from ..instrument.daq import DQ_DT
    from ..instrument.heads import noise_block
    from ..numerics.toolbox import S_REJECTED, S_STEPS
    from ..physics import rate_state
    from ..physics.parameters import I_TA, I_U0, I_UDOT, I_VS

    sc = scenes.load(scene_name)
    need = 1.2 * (start + seconds) * sc.drive_speed + 1e-3
    travel = min(need, schema.VALUES["stage.travel"].quantity.high)
    sc = scenes.with_overrides(sc, [f"stage.travel={travel!r}"])
    eng = sc.engine()
    eng.warm_up()
    rate = eng.sample_rate
    eng.advance(int(round(start * rate)))
    s, c, w = eng._s, eng._c, eng._w
    n = int(round(seconds * rate))
    rec = np.empty((n, 4))
    rec_y = np.empty((n, s.y.size))
    rec_h = np.empty(n)
    steps = np.empty(n)
    rejected = np.empty(n)
    slow = np.empty(n, bool)
    one = np.empty((1, N_CH))
    contact = True
    for i in range(n):
        rec_y[i] = s.y
        rec_h[i] = s.es[E_H]
        st0, rj0 = w.stats[S_STEPS], w.stats[S_REJECTED]
        advance(1, s, c, w, eng._noise, one)
        contact = contact and eng.in_contact
        rec[i] = c.k[I_U0], c.k[I_UDOT], c.k[I_TA], c.k[I_VS]
        steps[i] = w.stats[S_STEPS] - st0
        rejected[i] = w.stats[S_REJECTED] - rj0
        slow[i] = s.y[1] < 0.0  # x2: the tip's speed relative to the drive's
    rsf = rate_state.is_rate_state(sc.contact.law)  # then y[1] is a state variable
    tier = contact_tier(s.md)

    def replay(w3, k, y, m):
        replay_contact(
            rec[:m], rec_y, rec_h, k, c.st[ST_RTOL], c.atol, c.dq[DQ_DT], tier, y, w3.stats, w3.wc,
            w3.t_sub, w3.y_sub, w3.f0, w3.f1, w3.k1, w3.k2, w3.u, w3.ynew, w3.ft, w3.J, w3.M, w3.piv,
            w3.jstate,
        )  # fmt: skip

    replay(sc.engine()._w, c.k.copy(), s.y.copy(), 2)  # compiled (first use) outside the timing
    z = sc.engine()._noise
    noise_block(z.rng, z.nz, z.ns, z.rows, np.empty((2, 2)))  # compiled outside the timing
    loop_s, quiet_s, contact_s, noise_s = [], [], [], []
    for _ in range(repeats):
        out = np.empty((n, N_CH))
        for noisy, times in ((True, loop_s), (False, quiet_s)):
            e2 = sc.engine()
            e2.advance(int(round(start * rate)))
            t = time.perf_counter()
            advance(n, e2._s, e2._c, e2._w, e2._noise if noisy else quiet_noise(), out)
            times.append(time.perf_counter() - t)
        z = sc.engine()._noise
        two = np.empty((n, 2))
        t = time.perf_counter()
        noise_block(z.rng, z.nz, z.ns, z.rows, two)
        noise_s.append(time.perf_counter() - t)
        k, y, w3 = c.k.copy(), s.y.copy(), sc.engine()._w
        t = time.perf_counter()
        replay(w3, k, y, n)
        contact_s.append(time.perf_counter() - t)
    ns = 1e9 / n

    def per(mask):
        m = int(mask.sum())
        return {
            "fraction": m / n,
            "steps_per_sample": float(steps[mask].sum() / m) if m else float("nan"),
            "rejected_per_sample": float(rejected[mask].sum() / m) if m else float("nan"),
        }

    loop_ns = float(np.median(loop_s)) * ns
    quiet_ns = float(np.median(quiet_s)) * ns
    contact_ns = float(np.median(contact_s)) * ns
    return {
        "seconds": seconds,
        "in_contact_throughout": bool(contact),
        "tick_loop_ns_per_tick": loop_ns,
        "tick_loop_quiet_ns_per_tick": quiet_ns,
        "noise_in_loop_ns_per_tick": loop_ns - quiet_ns,
        "contact_ns_per_tick": contact_ns,
        "rest_of_loop_ns_per_tick": quiet_ns - contact_ns,
        "noise_alone_ns_per_tick": float(np.median(noise_s)) * ns,
        "stick": None if rsf else per(slow),
        "slip": None if rsf else per(~slow),
        "all": per(np.ones(n, bool)),
    }


__all__ = ["realtime", "against_lsoda", "breakdown"]
