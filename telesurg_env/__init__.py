"""TeleSurg: a Gymnasium testbed of the low-cost telesurgery arm of Dinger et al. (2012).

Importing the package registers the environments:

* ``TeleSurg/LeadScrew-v0``: one lead-screw axis (x, y or z);
* ``TeleSurg/Arm4DOF-v0``: the whole arm, x, y, z and the forearm rotation theta;
* ``TeleSurg/LeadScrew-v0`` is also available batched, as a Gymnasium ``VectorEnv``:
  ``gym.make_vec("TeleSurg/LeadScrew-v0", num_envs=N, vectorization_mode="vector_entry_point")``
  or :class:`telesurg_env.envs.vector.LeadScrewVectorEnv` directly.
"""

from gymnasium.envs.registration import register, registry

from telesurg_env.effects import EFFECTS, make_effect
from telesurg_env.params import ArmParams, AxisParams, IRCameraParams, StepperParams, paper_axis

__all__ = [
    "EFFECTS",
    "ArmParams",
    "AxisParams",
    "IRCameraParams",
    "StepperParams",
    "make_effect",
    "paper_axis",
]

__version__ = "0.1.0"

if "TeleSurg/LeadScrew-v0" not in registry:
    register(
        id="TeleSurg/LeadScrew-v0",
        entry_point="telesurg_env.envs.lead_screw:LeadScrewEnv",
        vector_entry_point="telesurg_env.envs.vector:LeadScrewVectorEnv",
        max_episode_steps=1000,
    )
if "TeleSurg/Arm4DOF-v0" not in registry:
    register(
        id="TeleSurg/Arm4DOF-v0",
        entry_point="telesurg_env.envs.arm:Arm4DOFEnv",
        max_episode_steps=1000,
    )
