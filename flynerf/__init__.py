"""FlyNeRF: NeRF-based aerial mapping that sends the drone back where its reconstruction is weak."""

import os as _os

__version__ = "0.1.0"

# OpenMP threads (torch's and numba's) that wait for work sleep instead of spinning. The
# station shares its cores with the Zenoh router, the drone link and, in simulation, the
# vehicle; spinning threads there starve the ones with work (docs/experiments/openmp-wait.md).
# Read once, when torch or numba first loads; a value set in the environment is kept.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
