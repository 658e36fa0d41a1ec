"""The one registry of the reference policies by name: ``name -> factory(env, **options)``.

Every command that takes ``--policy NAME`` (``vservo-gym evaluate``, ``demo``, ``compare``)
builds the policy here, with :func:`make`; each factory is a policy's ``from_env``, which reads
``dt``, the action space and the :class:`~vservo_gym.sim.kinematics.RobotLimits` of a single
or native vector env (or of an :class:`~vservo_gym.policies.base.EnvParts`, for another
batch of envs).  Trained agents live above this layer (:mod:`vservo_gym.rl`): they are not
names here; the commands ask the agent hook for a name that :func:`names` does not list.

Example::

    >>> import gymnasium as gym, vservo_gym
    >>> env = gym.make("vservo/Parking-v1")
    >>> names()
    ('analytic', 'oracle', 'pbvs', 'planner', 'planner_oracle', 'random', 'zero')
    >>> type(make("analytic", env)).__name__
    'AnalyticPolicy'
"""
from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np

from vservo_gym.policies.analytic import AnalyticPolicy
from vservo_gym.policies.base import env_parts
from vservo_gym.policies.pbvs import OraclePolicy, PolarPBVSPolicy
from vservo_gym.policies.planner import PlannerOracle, VisibilityPlanner

__all__ = ["ZeroPolicy", "RandomPolicy", "register", "names", "make"]

Factory = Callable[..., Any]  #: ``factory(env, **options) -> policy`` with SB3's ``predict``


class ZeroPolicy:
    """``(v, w) = (0, 0)``: the robot stands still (a floor for every metric).

    :param action_space: the single env's ``(v, w)`` Box (its shape and dtype).
    :param observation_space: the single env's observation space (tells a batch from one
        observation on any observation kind); None: the ``features`` key decides.
    """

    observation_keys: tuple[str, ...] = ()  #: reads no observation key (any observation kind fits)

    def __init__(self, action_space: Any, observation_space: Any = None) -> None:
        self.low, self.high = np.asarray(action_space.low, np.float32), np.asarray(action_space.high, np.float32)
        self.observation_space = observation_space

    @classmethod
    def from_env(cls, env: Any, **options: Any) -> "ZeroPolicy":
        parts = env_parts(env)
        return cls(parts.action_space, parts.observation_space, **options)

    def reset(self) -> None:
        pass

    def _shape(self, obs: Mapping[str, Any]) -> tuple[int, ...]:
        spaces = getattr(self.observation_space, "spaces", None)
        key = next((k for k in obs if spaces is not None and k in spaces), None)
        if key is None:
            return (2,) if np.ndim(obs["features"]) == 2 else (len(obs["features"]), 2)
        batched = np.ndim(obs[key]) > len(spaces[key].shape)
        return (len(obs[key]), 2) if batched else (2,)

    def _act(self, shape: tuple[int, ...]) -> np.ndarray:
        return np.zeros(shape, np.float32)

    def predict(self, obs: Mapping[str, Any], state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3-style predict for one observation or a batch."""
        return self._act(self._shape(obs)), state


class RandomPolicy(ZeroPolicy):
    """Uniform samples of the action space, from ``numpy.random.default_rng(seed)`` (one stream
    for the batch; the same draws as ``action_space.seed(seed); action_space.sample()`` for one env).

    :param seed: the stream's seed (None: fresh entropy).  Other parameters as :class:`ZeroPolicy`.
    """

    def __init__(self, action_space: Any, observation_space: Any = None, seed: int | None = 0) -> None:
        super().__init__(action_space, observation_space)
        self.rng = np.random.default_rng(seed)

    def _act(self, shape: tuple[int, ...]) -> np.ndarray:
        return self.rng.uniform(self.low, self.high, shape).astype(np.float32)


_FACTORIES: dict[str, Factory] = {
    "analytic": AnalyticPolicy.from_env, "oracle": OraclePolicy.from_env, "pbvs": PolarPBVSPolicy.from_env,
    "planner": VisibilityPlanner.from_env, "planner_oracle": PlannerOracle.from_env,
    "random": RandomPolicy.from_env, "zero": ZeroPolicy.from_env,
}


def register(name: str, factory: Factory) -> None:
    """Add the policy ``name`` (``factory(env, **options)``); a name already registered is a ``ValueError``."""
    if not isinstance(name, str) or not name:
        raise TypeError(f"policy name must be a non-empty str, got {name!r}")
    if not callable(factory):
        raise TypeError(f"factory of policy {name!r} must be callable, got {type(factory).__name__}")
    if name in _FACTORIES:
        raise ValueError(f"policy {name!r} is already registered")
    _FACTORIES[name] = factory


def names() -> tuple[str, ...]:
    """The registered policy names, sorted."""
    return tuple(sorted(_FACTORIES))


def make(name: str, env: Any, **options: Any) -> Any:
    """The policy ``name`` for ``env`` (single or native vector env, or an
    :class:`~vservo_gym.policies.base.EnvParts`); ``options`` go to its ``from_env``.

    :raises ValueError: an unknown name (the message lists the registered ones).
    """
    factory = _FACTORIES.get(name) if isinstance(name, str) else None
    if factory is None:
        raise ValueError(f"unknown policy {name!r}; choose one of {names()}")
    return factory(env, **options)
