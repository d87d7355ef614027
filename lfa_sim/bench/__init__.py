"""Benchmarks, measured side by side in one run: one module per benchmark.

* :mod:`.workprecision`: speed against error, lfa-sim's tiers against scipy's ``solve_ivp``;
* :mod:`.realtime`: the instrument against the wall clock, and its memory over a long run;
* :mod:`.interface`: the served instrument under load (round trips, subscribers, CPU);
* :mod:`.abuse`: the served instrument under attack (memory, a bystander's round trips and blocks).
"""

from .abuse import abuse
from .interface import interface
from .realtime import realtime
from .workprecision import plot, run

__all__ = ["run", "plot", "realtime", "interface", "abuse"]
