"""lfa-sim: a virtual lateral force apparatus.

The physics of a hard paraboloid tip ploughing a viscoplastic polymer film,
the instrument around it, and a hardware-style interface.  SI units inside.
"""

__version__ = "0.1.0"

from . import cache  # noqa: E402

cache.configure()  # before any kernel is compiled

from . import _moved  # noqa: E402

_moved.install()  # the old import paths of the modules that moved, for one release

from .config.schema import model_parameters as make_parameters  # noqa: E402
from .errors import LfaSimError, ParameterError, SolverError  # noqa: E402
from .physics.parameters import Parameters  # noqa: E402

__all__ = ["Parameters", "make_parameters", "LfaSimError", "ParameterError", "SolverError", "__version__"]
