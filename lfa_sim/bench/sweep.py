"""``lfa-sim bench sweep``: a sweep's points per second on 1 and 2 local workers."""

from __future__ import annotations

import time

import numpy as np


def sweep_bench(points: int = 32, duration: float = 5.0, progress=print) -> dict:
    """The same ``points``-point sweep of fig6 (drive speed on a log grid, ``duration`` s each) on a
    LocalCluster of 1 and then 2 workers, each warmed first (the kernels loaded on every worker):
    points per second, the scaling efficiency (speed-up / workers), and the per-task overhead (the
    wall time per point and worker, less a point's own compute time)."""
    from distributed import Client

    from ..outputs import sweep as S

    axes = [S.parse_grid(f"operating.drive_speed=2e-6..40e-6:{points}:log")]
    opts = S.SweepOptions(duration=duration, measures=("regime", "lateral_force_mean_N", "compute_s"))
    rows = {}
    reference = None
    for workers in (1, 2):
        progress(f"  {workers} worker(s) ...")
        with S.local_cluster(workers) as cluster, Client(cluster) as client:
            warm = S.SweepOptions(duration=0.01, measures=("regime",))
            S.sweep(
                "fig6", [S.parse_grid(f"operating.drive_speed=1e-5..2e-5:{2 * workers}")], warm, client=client
            )
            tick = time.perf_counter()
            ds = S.sweep("fig6", axes, opts, client=client)
            wall = time.perf_counter() - tick
        compute = float(np.nanmean(ds["compute_s"].values))
        rows[workers] = {
            "wall_s": wall,
            "points_per_s": points / wall,
            "compute_per_point_s": compute,
            "overhead_per_task_s": wall * workers / points - compute,
        }
        values = ds["lateral_force_mean_N"].values
        reference = values if reference is None else reference
        rows[workers]["same_numbers_as_1_worker"] = bool(np.array_equal(values, reference, equal_nan=True))
    eff = rows[2]["points_per_s"] / rows[1]["points_per_s"] / 2
    return {"points": points, "duration_s": duration, "workers": rows, "scaling_efficiency": eff}


__all__ = ["sweep_bench"]
