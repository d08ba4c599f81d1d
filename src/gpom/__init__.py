"""gpom: Bayesian occupancy maps from range sensors with uncertain inputs."""

from gpom.errors import GpomError, InputError, NotFittedError
from gpom.scan import Scan, SensorModel

__version__ = "0.1.0"

__all__ = ["GpomError", "InputError", "NotFittedError", "Scan", "SensorModel", "__version__"]
