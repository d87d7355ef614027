"""Benchmarks, measured side by side in one run: one module per benchmark.

* :mod:`.workprecision`: speed against error, lfa-sim's tiers against scipy's ``solve_ivp``;
* :mod:`.realtime`: the instrument against the wall clock, and its memory over a long run;
* :mod:`.interface`: the served instrument under load (round trips, subscribers, CPU);
* :mod:`.abuse`: the served instrument under attack (memory, a bystander's round trips and blocks);
* :mod:`.secop`: the SECoP node's update lines per client, and what activated clients cost;
* :mod:`.idle`: what an idle served instrument costs (CPU, and how far its clock runs);
* :mod:`.sweep`: a sweep's points per second on 1 and 2 local dask workers;
* :mod:`.rate_state`: a velocity step on the rate-and-state spring-slider against scipy, at equal error;
* :mod:`.coldstart`: each entry point on an empty kernel cache, then on the warm one.
"""

from .abuse import abuse
from .coldstart import cold_start
from .idle import idle
from .interface import interface
from .rate_state import velocity_step_bench
from .realtime import against_lsoda, breakdown, realtime
from .secop import secop_bench
from .sweep import sweep_bench
from .workprecision import plot, run

__all__ = [
    "run", "plot", "realtime", "against_lsoda", "breakdown", "interface", "abuse", "idle", "sweep_bench",
    "velocity_step_bench", "cold_start", "secop_bench",
]  # fmt: skip
