"""gpom: Bayesian occupancy maps from range sensors with uncertain inputs."""

from gpom.core.grid import OccupancyGrid
from gpom.core.mapper import GPOccupancyMap
from gpom.core.scan import Scan, SensorModel
from gpom.errors import GpomError, InputError, NotFittedError

__version__ = "0.1.0"

__all__ = [
    "GPOccupancyMap",
    "GpomError",
    "InputError",
    "NotFittedError",
    "OccupancyGrid",
    "Scan",
    "SensorModel",
    "__version__",
]
