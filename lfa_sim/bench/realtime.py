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

    from .. import scenes, schema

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


def against_lsoda(scene_name="fig6", seconds=20.0, repeats=3, progress=print) -> dict:
    """The whole instrument against a user's scipy script, side by side in one run: ``seconds``
    of the scene through the tick loop (noise, loop, DAQ at its rate), and scipy's LSODA (rtol
    1e-6, a numpy right-hand side, as the work-precision bench's baseline) on the bare Eq. (26)
    of the same contact and operating point over the same time, from steady sliding perturbed by
    1%.  Medians of ``repeats``; the ratio holds across hosts where absolute speeds do not.
    None for a rate-and-state scene (no Eq. (26) to solve)."""
    from .. import scenes
    from ..physics import rate_state
    from ..trajectory import initial_state, state_scales
    from .workprecision import scipy_time, user_rhs_factory

    sc = scenes.load(scene_name)
    if rate_state.is_rate_state(sc.contact.law):
        return None  # Eq. (26) is the ploughing contact's: nothing to compare with
    inst = []
    ticks = 0
    for _ in range(repeats):
        eng = sc.engine()
        eng.warm_up()
        t = time.perf_counter()
        for _block in eng.run(seconds):
            pass
        inst.append(time.perf_counter() - t)
        ticks = eng.samples
    p, fn, vs = sc.contact, sc.normal_force, sc.drive_speed
    f, _jac = user_rhs_factory(p, fn, vs)
    y0 = initial_state(p, fn, vs, start="steady")
    scl = state_scales(p, fn, vs)
    atol = np.array([scl["x1"], scl["v"], scl["z"]]) * 1e-6
    t_out = np.arange(int(round(seconds * 1e4)) + 1) / 1e4
    lsoda = []
    for _ in range(repeats):
        sec, sol = scipy_time(f, y0[:3], seconds, t_out, "LSODA", 1e-6, atol)
        lsoda.append(sec)
    progress(f"  instrument {np.median(inst):.3f} s, LSODA on Eq. (26) {np.median(lsoda):.3f} s")
    return {
        "seconds": seconds,
        "instrument_s": float(np.median(inst)),
        "lsoda_s": float(np.median(lsoda)),
        "ratio": float(np.median(lsoda) / np.median(inst)),
        "ns_per_tick": float(np.median(inst) / max(ticks, 1) * 1e9),
        "lsoda_status": int(sol.status),
    }


__all__ = ["realtime", "against_lsoda"]
