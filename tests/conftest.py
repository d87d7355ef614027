import numpy as np
import pytest

from lfa_sim.physics.parameters import Parameters


@pytest.fixture
def table1():
    return Parameters()


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


# -- the kernel cache, warmed once before the workers start --------------------------------------
# With an empty cache, the first tests on each worker would compile the same kernels at the same
# time (the tick loop takes about 30 s, each tier's integrator as long). The controller compiles
# them first, a process for each, so every worker and server loads them. This is what the first
# run of a command does anyway; the cold starts themselves are tested in copies of the package
# with caches of their own (tests/test_first_hour.py, tests/test_cache.py).
WARM = (
    # the tick loop with each of its contact steppers: the ploughing model's, the laws'
    "from lfa_sim.config import scenes\nscenes.load('fig6').engine().advance(100)\n",
    "from lfa_sim.config import scenes\nscenes.load('rate_state').engine().advance(100)\n",
    # the integrators of each tier
    "from lfa_sim.physics.parameters import Parameters\n"
    "from lfa_sim.trajectory.run import simulate\n"
    "for model in ('reduced', 'quasistatic', 'full'):\n"
    "    simulate(Parameters(), 7.2e-3, 28e-6, 0.01, model=model)\n",
)


def warm() -> tuple:
    """Compile (or load) the kernels of :data:`WARM`, a process each; ``(seconds, failures)``.
    CI calls it while it installs the rest (``.ci/run``), so that the tests find the cache full."""
    import subprocess
    import sys
    import time

    t0 = time.monotonic()
    procs = [subprocess.Popen([sys.executable, "-c", c], stderr=subprocess.PIPE, text=True) for c in WARM]
    failed = [err for p in procs for err in [p.communicate()[1]] if p.returncode != 0]
    return time.monotonic() - t0, failed


def pytest_configure(config):
    import sys

    if hasattr(config, "workerinput") or config.option.collectonly:
        return  # a worker, or nothing to run
    took, failed = warm()
    if took > 5 or failed:  # said only when it compiled, or failed (the tests will show why)
        why = f"; failed: {failed[0][-300:]}" if failed else ""
        sys.stderr.write(f"kernel cache warmed in {took:.0f} s{why}\n")
