"""gpom: Bayesian occupancy maps from range sensors with uncertain inputs."""

from gpom.errors import GpomError, InputError, NotFittedError
from gpom.grid import OccupancyGrid
from gpom.mapper import GPOccupancyMap
from gpom.scan import Scan, SensorModel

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
