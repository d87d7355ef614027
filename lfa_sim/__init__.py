"""lfa-sim: a virtual lateral force apparatus.

The physics of a hard paraboloid tip ploughing a viscoplastic polymer film,
the instrument around it, and a hardware-style interface.  SI units inside.
"""

__version__ = "0.1.0"

from . import _cache  # noqa: E402

_cache.configure()  # before any kernel is compiled

from .errors import LfaSimError, ParameterError, SolverError  # noqa: E402
from .physics.parameters import Parameters  # noqa: E402
from .schema import model_parameters as make_parameters  # noqa: E402

__all__ = ["Parameters", "make_parameters", "LfaSimError", "ParameterError", "SolverError", "__version__"]
