"""The world a run happens in: its description (:mod:`~fovmpc.world.spec`), the one builder
(:mod:`~fovmpc.world.build`), the push schedule (:mod:`~fovmpc.world.pushes`) and the Sec. IV model plant
(:mod:`~fovmpc.world.model_plant`)."""

from .build import World, WorldSeeds, build_world, disturbance_models, initial_state, seeds_for
from .model_plant import ModelPlant, random_initial_state
from .pushes import PushSchedule, place_near_face
from .spec import DisturbanceSpec, InitialSpec, NoiseSpec, PushSpec, RealtimeSpec, RotorPySpec, WorldSpec

__all__ = [
    "DisturbanceSpec",
    "InitialSpec",
    "ModelPlant",
    "NoiseSpec",
    "PushSchedule",
    "PushSpec",
    "RealtimeSpec",
    "RotorPySpec",
    "World",
    "WorldSeeds",
    "WorldSpec",
    "build_world",
    "disturbance_models",
    "initial_state",
    "place_near_face",
    "random_initial_state",
    "seeds_for",
]
