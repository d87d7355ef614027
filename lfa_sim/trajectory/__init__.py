"""Trajectories of the contact: choose a tier, integrate, check the energy balance.

* :mod:`.plan`: the tier a scene needs and the error each dropped effect would cost;
* :mod:`.run`: :class:`Run` (block by block, bounded memory) and :func:`simulate`;
* :mod:`.analysis`: the regime and the limit cycle of a run.
"""

from .analysis import analyse, relative_difference
from .plan import MODELS, Plan, initial_state, plan, state_scales
from .run import STIFF_METHODS, Run, Trajectory, simulate

__all__ = [
    "MODELS",
    "Plan",
    "Run",
    "STIFF_METHODS",
    "Trajectory",
    "analyse",
    "initial_state",
    "plan",
    "relative_difference",
    "simulate",
    "state_scales",
]
