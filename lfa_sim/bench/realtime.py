"""``lfa-sim bench realtime``: the instrument against the wall clock, and its memory."""

from __future__ import annotations

import time

import numpy as np


def realtime(scene_name="fig6", duration=3600.0, chunk=60.0, progress=print):
    """The instrument against the wall clock: ``duration`` s of a scene, timed per ``chunk``.

    Returns the median real-time factor over the chunks (noise and the
    finite-bandwidth loop on, as the scene says), and the memory held at the
    start and the end of the run (resident set size and Python allocations).
    """
    import resource
    import tracemalloc

    from .. import scenes

    sc = scenes.load(scene_name)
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
    }


__all__ = ["realtime"]
