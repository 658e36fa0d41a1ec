"""vservo-gym: visual servoing of nonholonomic mobile robots (the parking problem).

Importing the package registers ``vservo/Parking-v0`` (with a native vector env) and
``vservo/ParkingGoal-v0``.
"""
from gymnasium.envs.registration import register, registry

__version__ = "0.2.0"

MAX_EPISODE_STEPS = 1000  # 100 s at 10 Hz: the paper's controller converges in about 60-80 s

if "vservo/Parking-v0" not in registry:
    register(
        id="vservo/Parking-v0",
        entry_point="vservo_gym.envs.parking:ParkingEnv",
        vector_entry_point="vservo_gym.envs.vector:ParkingVectorEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )
if "vservo/ParkingGoal-v0" not in registry:
    register(
        id="vservo/ParkingGoal-v0",
        entry_point="vservo_gym.envs.parking:ParkingGoalEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )
