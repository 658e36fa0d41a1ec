"""Validation during training (checkpoint selection) with the runner and the agent wrapper of the
reported numbers: the model under training as a :class:`vservo_gym.rl.zoo.Agent` (its inputs from
:class:`vservo_gym.rl.obs.AgentInputs`, the training ``VecNormalize`` statistics applied as a
loaded agent applies its sidecar's) rolled out by :func:`vservo_gym.tools.rollout.run`, episode
``k`` on seed ``seed + k``, in waves of ``num_envs`` envs exactly as
:func:`vservo_gym.tools.evaluation.evaluate` runs them: a validation and an evaluation of the same
model on the same seeds are the same episodes (``tests/test_validation.py``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import vservo_gym  # noqa: F401  (registers the envs)
from vservo_gym.rl.obs import ObsSpec
from vservo_gym.rl.zoo import Agent
from vservo_gym.tools.rollout import EpisodeMetrics, Recorder, run

__all__ = ["ValidationEnvs", "live_agent", "validate"]


@dataclass(frozen=True)
class ValidationEnvs:
    """Where and on what inputs a run validates: ``num_envs`` native envs of ``env_id`` with
    ``env_kwargs`` (no domain randomization, no shaping, no curriculum: the env's own episodes),
    the agent's inputs ``spec``."""

    env_id: str
    spec: ObsSpec
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    num_envs: int = 20


def live_agent(model: Any, spec: ObsSpec, name: str = "validation") -> Agent:
    """``model`` (being trained) as the :class:`Agent` that :func:`vservo_gym.rl.zoo.load` would give
    from its saved files now: the training env's ``VecNormalize`` observation statistics, copied."""
    vn = model.get_vec_normalize_env()
    rms = None
    if vn is not None and getattr(vn, "norm_obs", False):
        rms = {"mean": vn.obs_rms.mean.copy(), "var": vn.obs_rms.var.copy(), "epsilon": vn.epsilon, "clip_obs": vn.clip_obs}
    return Agent(model, spec, rms, {"name": name})


class _Returns(Recorder):
    """The undiscounted return of each env's measured episode (the env's own reward)."""

    def on_reset(self, envs: Any, obs: dict, info: dict) -> None:
        self.sum = np.zeros(envs.num_envs)
        self.by_env: dict[int, float] = {}

    def on_step(self, envs, obs, action, reward, terminated, truncated, info, live) -> None:
        self.sum[live] += np.asarray(reward, dtype=np.float64)[live]

    def on_end(self, envs: Any, i: int, info: dict) -> None:
        self.by_env[i] = float(self.sum[i])


def validate(agent: Any, where: ValidationEnvs, episodes: int, seed: int) -> tuple[list[float], list[int], list[bool]]:
    """``(returns, lengths, successes)`` of ``episodes`` episodes of ``agent``, in episode order."""
    returns: list[float] = []
    lengths: list[int] = []
    successes: list[bool] = []
    B = min(int(where.num_envs), int(episodes))
    for first in range(0, episodes, B):
        n = min(B, episodes - first)
        envs = gym.make_vec(where.env_id, num_envs=n, vectorization_mode="vector_entry_point", **where.env_kwargs)
        metrics, ret = EpisodeMetrics(), _Returns()
        try:
            run(agent, envs.unwrapped, [seed + first + i for i in range(n)], [metrics, ret])
        finally:
            envs.close()
        for r in sorted(metrics.records, key=lambda r: r["env"]):
            returns.append(ret.by_env[r["env"]])
            lengths.append(r["steps"])
            successes.append(r["success"])
    return returns, lengths, successes
