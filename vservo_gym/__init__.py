"""vservo-gym: visual servoing of nonholonomic mobile robots (the parking problem).

Importing the package registers ``vservo/Parking-v0`` (the paper's scene by default, with a
native vector env), ``vservo/ParkingGoal-v0``, the named benchmark settings of
:mod:`vservo_gym.envs.benchmark` (:data:`BENCHMARK_IDS`, each also as a goal env) and the
benchmark seen through the camera (:data:`PIXEL_IDS`: the image, the front-end's features, both).
"""
from gymnasium.envs.registration import register, registry

__version__ = "0.5.0"

MAX_EPISODE_STEPS = 1000  # 100 s at 10 Hz: the paper's controller converges in about 60-80 s

#: setting name -> Gymnasium id of the benchmark (definitions: :mod:`vservo_gym.envs.benchmark`)
BENCHMARK_IDS = {
    "benchmark": "vservo/ParkingBenchmark-v0",
    "noise_2px": "vservo/ParkingBenchmark-Noise2px-v0",
    "dropout_0.3": "vservo/ParkingBenchmark-Dropout-v0",
    "narrow_fov": "vservo/ParkingBenchmark-NarrowFOV-v0",
}

#: observation mode -> Gymnasium id of the benchmark seen through the camera (:mod:`vservo_gym.envs.observation`)
PIXEL_IDS = {
    "image": "vservo/ParkingBenchmark-Image-v0",
    "frontend": "vservo/ParkingBenchmark-Frontend-v0",
    "image+frontend": "vservo/ParkingBenchmark-ImageFrontend-v0",
}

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
for _setting, _id in BENCHMARK_IDS.items():
    if _id not in registry:
        register(id=_id, entry_point="vservo_gym.envs.benchmark:make_env",
                 vector_entry_point="vservo_gym.envs.benchmark:make_vector_env",
                 max_episode_steps=MAX_EPISODE_STEPS, kwargs={"setting": _setting})
    _goal_id = _id.replace("ParkingBenchmark", "ParkingGoalBenchmark")
    if _goal_id not in registry:
        register(id=_goal_id, entry_point="vservo_gym.envs.benchmark:make_goal_env",
                 max_episode_steps=MAX_EPISODE_STEPS, kwargs={"setting": _setting})
for _mode, _id in PIXEL_IDS.items():
    if _id not in registry:
        register(id=_id, entry_point="vservo_gym.envs.benchmark:make_env",
                 vector_entry_point="vservo_gym.envs.benchmark:make_vector_env",
                 max_episode_steps=MAX_EPISODE_STEPS, kwargs={"setting": "benchmark", "observation": _mode})
