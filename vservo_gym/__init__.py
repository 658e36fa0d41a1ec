"""vservo-gym: visual servoing of nonholonomic mobile robots (the parking problem).

Importing the package registers ``vservo/Parking-v1`` (the paper's scene by default, with a
native vector env), ``vservo/ParkingGoal-v1``, the named benchmark settings of
:mod:`vservo_gym.envs.benchmark` (:data:`BENCHMARK_IDS`, each also as a goal env) and the
benchmark seen through the camera (:data:`PIXEL_IDS`: the image, the front-end's features, both).

Versions (Gymnasium's convention: a change of what a seed produces bumps the version):

* ``-v1`` (0.6.0, the default): success is *parked*: inside the tolerance and stopped for
  ``park_steps`` (1 s) in a row (:class:`vservo_gym.sim.ParkingConfig`'s ``success_rule="parked"``).
* ``-v0``: success is *reached*: inside the tolerance at any one step (``success_rule="reached"``);
  still registered, unchanged, so that every published v0 number can be reproduced
  (:data:`BENCHMARK_IDS_V0`, :data:`PIXEL_IDS_V0`).
"""
from gymnasium.envs.registration import register, registry

__version__ = "0.9.0"

MAX_EPISODE_STEPS = 1000  # 100 s at 10 Hz: the paper's controller converges in about 60-80 s

#: the env version -> its ``success_rule`` (:class:`vservo_gym.sim.ParkingConfig`)
SUCCESS_RULE_OF_VERSION = {0: "reached", 1: "parked"}
VERSION = 1  #: the current version, the default everywhere
ENV_ID = "vservo/Parking-v1"  #: the base env at the current version
GOAL_ENV_ID = "vservo/ParkingGoal-v1"
PARKING_IDS = tuple(f"vservo/Parking-v{v}" for v in SUCCESS_RULE_OF_VERSION)  #: the base env at every version

_SETTING_IDS = {"benchmark": "vservo/ParkingBenchmark", "noise_2px": "vservo/ParkingBenchmark-Noise2px",
                "dropout_0.3": "vservo/ParkingBenchmark-Dropout", "narrow_fov": "vservo/ParkingBenchmark-NarrowFOV"}
_PIXEL_IDS = {"image": "vservo/ParkingBenchmark-Image", "frontend": "vservo/ParkingBenchmark-Frontend",
              "image+frontend": "vservo/ParkingBenchmark-ImageFrontend"}

#: setting name -> Gymnasium id of the benchmark, v1 (definitions: :mod:`vservo_gym.envs.benchmark`)
BENCHMARK_IDS = {k: f"{v}-v1" for k, v in _SETTING_IDS.items()}
BENCHMARK_IDS_V0 = {k: f"{v}-v0" for k, v in _SETTING_IDS.items()}  #: the same settings, v0 (reached success)

#: observation mode -> Gymnasium id of the benchmark seen through the camera (:mod:`vservo_gym.envs.observation`)
PIXEL_IDS = {k: f"{v}-v1" for k, v in _PIXEL_IDS.items()}
PIXEL_IDS_V0 = {k: f"{v}-v0" for k, v in _PIXEL_IDS.items()}


def env_version(env_id: str) -> int | None:
    """The version of one of this package's ids (``"vservo/ParkingBenchmark-v0"`` -> 0), or None."""
    if isinstance(env_id, str) and env_id.startswith("vservo/"):
        tail = env_id.rsplit("-v", 1)
        if len(tail) == 2 and tail[1].isdigit():
            return int(tail[1])
    return None


#: the entry points of the feature-observation ids (tools.policy_env resolves an agent's id by them)
PARKING_ENTRY_POINT = "vservo_gym.envs.parking:make_parking_env"
BENCHMARK_ENTRY_POINT = "vservo_gym.envs.benchmark:make_env"


def _register(env_id: str, entry_point: str, vector_entry_point: str | None, **kwargs) -> None:
    if env_id not in registry:
        register(id=env_id, entry_point=entry_point, vector_entry_point=vector_entry_point,
                 max_episode_steps=MAX_EPISODE_STEPS, kwargs=kwargs)


for _v, _rule in SUCCESS_RULE_OF_VERSION.items():
    _register(f"vservo/Parking-v{_v}", PARKING_ENTRY_POINT, "vservo_gym.envs.vector:ParkingVectorEnv",
              success_rule=_rule)
    _register(f"vservo/ParkingGoal-v{_v}", "vservo_gym.envs.parking:make_parking_goal_env", None, success_rule=_rule)
    for _setting, _base in _SETTING_IDS.items():
        _register(f"{_base}-v{_v}", BENCHMARK_ENTRY_POINT, "vservo_gym.envs.benchmark:make_vector_env",
                  setting=_setting, success_rule=_rule)
        _register(f"{_base.replace('ParkingBenchmark', 'ParkingGoalBenchmark')}-v{_v}", "vservo_gym.envs.benchmark:make_goal_env",
                  None, setting=_setting, success_rule=_rule)
    for _mode, _base in _PIXEL_IDS.items():
        _register(f"{_base}-v{_v}", BENCHMARK_ENTRY_POINT, "vservo_gym.envs.benchmark:make_vector_env",
                  setting="benchmark", observation=_mode, success_rule=_rule)
