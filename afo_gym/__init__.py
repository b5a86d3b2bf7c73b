"""afo-gym: Gymnasium envs of uncertain nonlinear plants seen through an adaptive fuzzy observer.

Importing the package registers ``AFO-MassSpringDamper-v0``, ``AFO-HalfCar-v0`` and
``AFO-Plant-v0`` (any registered plant, ``plant=`` its name or spec), and three stock envs
behind the observer, ``AFO-Pendulum-v0``, ``AFO-MountainCarContinuous-v0`` and
``AFO-InvertedPendulum-v0`` (:mod:`afo_gym.wrappers`);
``gym.make("afo_gym:AFO-HalfCar-v0")`` works without a prior import.
"""

import os as _os
from importlib.metadata import version as _version

# numba's OpenMP threads wait passively between parallel calls unless the user says otherwise:
# spinning threads starve the working one whenever the cores are shared (measured: the vector
# env at N = 256 ran 4x slower on 2 threads than on 1; BENCHMARKS.md).  Read by libgomp when
# numba first launches a parallel kernel, so it must be set before that.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from afo_gym import _cache  # noqa: F401  (first: cache stamps that span the package's files)
from afo_gym._checks import UnexpectedKeywordError
from afo_gym.control import Controller, ControllerSpec, register_controller
from afo_gym.envs.registration import register_env
from afo_gym.fuzzy import FuzzyGrid, Gaussian, Sigmoid, SmoothPartition, TriangularPartition
from afo_gym.observer import KAPPA_ALIASES, KAPPAS, ObserverConfig, kappa
from afo_gym.plants import PLANTS, PlantSpec, register_plant
from afo_gym.sim import Simulator, Status

__version__ = _version("afo-gym")  # defined in pyproject.toml only

__all__ = [
    "KAPPAS", "KAPPA_ALIASES", "PLANTS", "Controller", "ControllerSpec", "FuzzyGrid",
    "Gaussian", "ObserverConfig", "PlantSpec", "Sigmoid", "Simulator", "SmoothPartition",
    "Status", "TriangularPartition", "UnexpectedKeywordError", "kappa", "register_controller",
    "register_env", "register_plant",
]

register_env("AFO-MassSpringDamper-v0", "afo_gym.envs.mass_spring_damper:MassSpringDamperEnv")
register_env("AFO-HalfCar-v0", "afo_gym.envs.half_car:HalfCarEnv")
register_env("AFO-Plant-v0", "afo_gym.envs.plant:PlantEnv")

# AFO-Pendulum-v0, AFO-MountainCarContinuous-v0, AFO-InvertedPendulum-v0: stock envs behind the
# observer (registered by importing the module; last, it builds on the rest of the package).
from afo_gym.wrappers import tasks as _wrapped_tasks  # noqa: E402, F401
