"""The benchmark, named: one definition of the task that training, evaluation, the
comparison and the README mean by "the benchmark".

==================  =========================================================================
setting             env kwargs on top of ``vservo/Parking-v1``
==================  =========================================================================
``benchmark``       ``scene="random", n_features=4, noise_px=0.3, dropout=0`` (default camera,
                    680x420 px, f = 700 px)
``noise_2px``       the benchmark at ``noise_px=2``
``dropout_0.3``     the benchmark at ``dropout=0.3`` (each feature missing in 30 % of frames)
``narrow_fov``      the benchmark with a 400x300 px usable window of the same camera
                    (``margin_px = (140, 60)``: 32 x 24 deg; same pixel noise in angle)
==================  =========================================================================

Common to all: success within ``position_tol = 5 cm`` and ``heading_tol = 2 deg`` of the goal,
within 100 s (1000 steps at 10 Hz), ``features_lost`` after 10 frames with fewer than 2
features, ``collision`` nearer than 20 cm to a point.  Each setting is registered as a
Gymnasium id (:data:`vservo_gym.BENCHMARK_IDS`) that ``gym.make`` and ``gym.make_vec`` build
with no keywords.

Seeds (disjoint): training envs from :data:`TRAIN_SEED` (env ``i`` seeded ``seed + i``), the
validation of training runs (checkpoint selection) from :data:`VALIDATION_SEED`, every
reported number (``vservo-gym evaluate``, the comparison) from :data:`TEST_SEED`: episode ``k``
is ``reset(seed=TEST_SEED + k)`` for every policy (paired comparisons), :data:`TEST_EPISODES`
episodes.

Example::

    >>> import gymnasium as gym, vservo_gym
    >>> env = gym.make("vservo/ParkingBenchmark-v1")
    >>> env.unwrapped.config.noise_px, env.unwrapped.config.num_features, env.unwrapped.config.success_rule
    (0.3, 4, 'parked')
    >>> gym.make("vservo/ParkingBenchmark-v0").unwrapped.config.success_rule
    'reached'
    >>> SETTINGS["narrow_fov"].kwargs()["camera"].margin_px
    (140.0, 60.0)

The benchmark seen through the camera is registered too (:data:`vservo_gym.PIXEL_IDS`:
``vservo/ParkingBenchmark-Image-v1``, ``-Frontend-v1``, ``-ImageFrontend-v1``): the same
scenes, seeds and task with ``observation="image"``, ``"frontend"`` or both
(:mod:`vservo_gym.envs.observation`).

Success (v1): the robot is *parked*: inside the tolerance with the applied command below
``stop_speed = 2 cm/s`` and ``stop_yaw_rate = 2 deg/s`` for ``park_steps = 10`` steps (1 s) in a
row; the episode ends when parked.  ``info`` reports ``reached`` (the tolerance entered at some
step), ``parked`` and the times to each.  Why these values: over the 1 s dwell a robot at the
stop thresholds moves at most 2 cm (less than half the 5 cm tolerance) and turns at most 2 deg
(the heading tolerance), so a pass through the goal never counts; the thresholds are above
what a stopped robot's last braking step leaves (the acceleration limits change ``v`` by
5 cm/s and ``w`` by 10 deg/s per step, so a command of zero is reached exactly).

Version History:

* v1 (0.6.0): success is parked (above) instead of reached; everything else, scenes,
  noise and dynamics, is the same for the same seed.  The v0 ids stay registered and unchanged
  (:data:`vservo_gym.BENCHMARK_IDS_V0`; ``Benchmark.kwargs(version=0)``).
* v0 (0.5.0): the pixel ids; the four settings unchanged.
* v0 (0.3.0): first named definition (the settings the comparison used since 0.1.0).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping

from vservo_gym import BENCHMARK_IDS, BENCHMARK_IDS_V0, MAX_EPISODE_STEPS, SUCCESS_RULE_OF_VERSION, VERSION

__all__ = ["Benchmark", "SETTINGS", "BENCHMARK", "TRAIN_SEED", "VALIDATION_SEED", "TEST_SEED", "TEST_EPISODES",
           "NARROW_MARGIN_PX", "camera_with_margin", "make_env", "make_vector_env"]

TRAIN_SEED = 0  #: training envs are seeded ``TRAIN_SEED + i``
VALIDATION_SEED = 10_000_000  #: training runs' evaluations (best-checkpoint selection)
TEST_SEED = 20_000_000  #: reported results: episode ``k`` is seed ``TEST_SEED + k``
TEST_EPISODES = 200  #: episodes per reported number
NARROW_MARGIN_PX = (140.0, 60.0)  #: the narrow FOV: 400x300 px usable of the 680x420 image


@dataclass(frozen=True)
class Benchmark:
    """One setting: its name, registered id and the env kwargs that define it.

    :param name: key in :data:`SETTINGS`.
    :param env_kwargs: :class:`~vservo_gym.sim.ParkingConfig` fields (``camera_margin_px``
        stands for the default camera with that margin).
    :param max_episode_steps: the time limit (steps of ``dt = 0.1`` s).
    """

    name: str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    max_episode_steps: int = MAX_EPISODE_STEPS

    @property
    def id(self) -> str:
        """The Gymnasium id at the current version (``gym.make(id)``)."""
        return BENCHMARK_IDS[self.name]

    def id_of(self, version: int) -> str:
        """The Gymnasium id at ``version`` (0 or 1)."""
        return {0: BENCHMARK_IDS_V0, 1: BENCHMARK_IDS}[_version(version)][self.name]

    def kwargs(self, version: int = VERSION, **overrides: Any) -> dict[str, Any]:
        """The ``vservo/Parking-v1`` kwargs of this setting at ``version`` (a fresh dict, with
        its ``success_rule``), with ``overrides``."""
        kw = {**self.env_kwargs, "success_rule": SUCCESS_RULE_OF_VERSION[_version(version)]}
        margin = kw.pop("camera_margin_px", None)
        kw.update(overrides)
        if margin is not None and "camera" not in overrides:
            kw["camera"] = camera_with_margin(kw, margin)
        return kw


def camera_with_margin(env_kwargs: Mapping[str, Any], margin_px: tuple[float, float]):
    """The camera that ``env_kwargs`` would use, with ``margin_px`` (a narrower usable image,
    same intrinsics: a pixel of noise stays the same angle)."""
    from vservo_gym.sim import ParkingConfig

    kw = {k: v for k, v in env_kwargs.items() if k != "max_episode_steps"}
    return dataclasses.replace(ParkingConfig.from_kwargs(**kw).effective_camera, margin_px=tuple(float(m) for m in margin_px))


_BASE = {"scene": "random", "n_features": 4, "noise_px": 0.3, "dropout": 0.0}
SETTINGS: dict[str, Benchmark] = {
    "benchmark": Benchmark("benchmark", _BASE),
    "noise_2px": Benchmark("noise_2px", {**_BASE, "noise_px": 2.0}),
    "dropout_0.3": Benchmark("dropout_0.3", {**_BASE, "dropout": 0.3}),
    "narrow_fov": Benchmark("narrow_fov", {**_BASE, "camera_margin_px": NARROW_MARGIN_PX}),
}
BENCHMARK = SETTINGS["benchmark"]  #: the benchmark itself


def _version(version: Any) -> int:
    if type(version) is not int or version not in SUCCESS_RULE_OF_VERSION:
        raise ValueError(f"benchmark version must be one of {sorted(SUCCESS_RULE_OF_VERSION)}, got {version!r}")
    return version


def _setting(setting: str) -> Benchmark:
    if not isinstance(setting, str):
        raise TypeError(f"benchmark setting must be a name in {sorted(SETTINGS)}, got {type(setting).__name__}")
    if setting not in SETTINGS:
        raise ValueError(f"unknown benchmark setting {setting!r}; known: {sorted(SETTINGS)}")
    return SETTINGS[setting]


def make_env(setting: str = "benchmark", **overrides: Any):
    """Entry point of the registered ids: :class:`~vservo_gym.envs.ParkingEnv` of a setting."""
    from vservo_gym.envs.parking import ParkingEnv, made

    return made(ParkingEnv, **_setting(setting).kwargs(**overrides))


def make_goal_env(setting: str = "benchmark", **overrides: Any):
    """Entry point of the goal-env ids: :class:`~vservo_gym.envs.ParkingGoalEnv` of a setting."""
    from vservo_gym.envs.parking import ParkingGoalEnv, made

    return made(ParkingGoalEnv, **_setting(setting).kwargs(**overrides))


def make_vector_env(num_envs: int = 1, setting: str = "benchmark", **overrides: Any):
    """Vector entry point of the registered ids: :class:`~vservo_gym.envs.vector.ParkingVectorEnv`."""
    from vservo_gym.envs.vector import ParkingVectorEnv

    overrides.setdefault("max_episode_steps", _setting(setting).max_episode_steps)
    return ParkingVectorEnv(num_envs=num_envs, **_setting(setting).kwargs(**overrides))
