"""Plants as plug-ins: one file each (pure right-hand sides, parameters, a spec), a registry.

The paper's two plants register themselves on import; a user's plant is one more file that
builds a :class:`PlantSpec` and calls :func:`register_plant` (see docs/examples).
"""

from afo_gym.plants.base import PLANTS, PlantSpec, plant_spec, register_plant
from afo_gym.plants.half_car import SPEC as HALF_CAR
from afo_gym.plants.half_car import HalfCarParams
from afo_gym.plants.mass_spring_damper import SPEC as MASS_SPRING_DAMPER
from afo_gym.plants.mass_spring_damper import MassSpringDamperParams

__all__ = ["HALF_CAR", "MASS_SPRING_DAMPER", "PLANTS", "HalfCarParams",
           "MassSpringDamperParams", "PlantSpec", "plant_spec", "register_plant"]
