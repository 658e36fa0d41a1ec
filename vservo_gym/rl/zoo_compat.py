"""RL Zoo (``rl_zoo3``) as a client: the names its hyperparameter files point to.

The shipped files (:data:`HYPERPARAMS_DIR`: ``ppo.yml``, ``sac.yml``) use standard RL Zoo keys
only; the project's extras go through what RL Zoo supports:

* ``env_wrapper: vservo_gym.rl.zoo_compat.ZooObsWrapper`` (kwargs ``command``, ``log_diff``,
  ``motion``): the dict observation becomes the agent's flat ``Box``
  (:class:`~vservo_gym.rl.obs.ParkingRLWrapper` with an :class:`~vservo_gym.rl.obs.ObsSpec`
  read from the env's own config), so ``normalize: true`` works;
* ``policy: vservo_gym.rl.sb3.MirrorPolicy``: RL Zoo imports a dotted policy name; the policy
  reads its ``mirror_sign`` from the observation space (:class:`ObsSpecBox`) when
  ``policy_kwargs`` do not give it (they do not under ``-optimize``: the sampler replaces them);
* ``callback: vservo_gym.rl.zoo_compat.ToleranceCurriculum`` (kwarg ``stages``): the tolerance
  curriculum of ``baselines/configs/*.yml`` on the training env only.

    python -m rl_zoo3.train --algo ppo --env vservo/ParkingBenchmark-v1 --gym-packages vservo_gym \\
        --conf-file vservo_gym/rl/zoo_hyperparams/ppo.yml

Imports Stable-Baselines3 (for the callback), not torch directly.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

try:
    from stable_baselines3.common.callbacks import BaseCallback
except ImportError as exc:  # pragma: no cover - depends on the install
    raise ImportError(f"vservo_gym.rl.zoo_compat needs the rl extra (pip install 'vservo-gym[rl]'): {exc}") from exc

import vservo_gym  # noqa: F401  (registers the envs)
from vservo_gym.rl.obs import ObsSpec, ParkingRLWrapper

__all__ = ["HYPERPARAMS_DIR", "ObsSpecBox", "ZooObsWrapper", "ToleranceCurriculum"]

#: the shipped RL Zoo hyperparameter files (``--conf-file``)
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "zoo_hyperparams"


class ObsSpecBox(spaces.Box):
    """The flat observation ``Box`` of an :class:`ObsSpec`, carrying it as ``obs_spec`` (so a
    policy built on the space alone, e.g. :class:`~vservo_gym.rl.sb3.MirrorPolicy`, knows the
    layout).  Equal to ``spec.space()`` for every Gymnasium / SB3 check."""

    def __init__(self, spec: ObsSpec) -> None:
        super().__init__(-np.inf, np.inf, (spec.dim,), dtype=np.float32)
        self.obs_spec = spec


class ZooObsWrapper(ParkingRLWrapper):
    """:class:`ParkingRLWrapper` for RL Zoo's ``env_wrapper``: the :class:`ObsSpec` comes from
    the wrapped env's config (any ``vservo/Parking*`` id with a dict observation) and the
    keyword arguments, which are YAML-friendly.

    :param command: the last applied command as 2 inputs.
    :param log_diff: > 0: also log-scaled image errors (``obs_log_diff`` of the project configs).
    :param motion: the paper's motion estimate as 4 inputs (``motion_obs``).
    :param deadband: the action dead band (``action_deadband``, :attr:`ObsSpec.deadband`).
    """

    def __init__(self, env: gym.Env, command: bool = True, log_diff: float = 0.0, motion: bool = False,
                 deadband: float = 0.0) -> None:
        spec = ObsSpec.from_parking_config(env.unwrapped.config, command=command, log_diff=log_diff, motion=motion)
        spec = dataclasses.replace(spec, deadband=deadband)
        super().__init__(env, spec)
        self.observation_space = ObsSpecBox(spec)

    def set_config(self, **fields: Any) -> None:
        """Replace fields of the simulator config (``position_tol``, ``heading_tol``, ...);
        called through ``VecEnv.env_method`` by :class:`ToleranceCurriculum`."""
        u = self.env.unwrapped
        u.config = dataclasses.replace(u.config, **fields)


class ToleranceCurriculum(BaseCallback):
    """Config fields on the *training* env, by fraction of the run's budget (RL Zoo's
    ``callback`` key; evaluation envs keep the env's defaults): the success tolerances, and for
    parking the stop thresholds, the dwell, ``success_rule`` and ``terminate_on_success``.

    :param stages: ``[[fraction, {position_tol: m, heading_tol: rad}], ...]``: from
        ``fraction * total_timesteps`` on, those config fields (the project configs'
        ``curriculum``).  Needs :class:`ZooObsWrapper` as the outermost env wrapper.
    """

    def __init__(self, stages: Sequence[Sequence[Any]], verbose: int = 0) -> None:
        super().__init__(verbose)
        parsed = []
        for stage in stages:
            if len(stage) != 2 or not isinstance(stage[1], dict):
                raise ValueError(f"curriculum stage {stage!r}: expected [fraction, {{field: value}}]")
            frac = float(stage[0])
            if not 0.0 <= frac <= 1.0:
                raise ValueError(f"curriculum stage {stage!r}: fraction must be in [0, 1]")
            # numbers as floats (YAML writes 1 for 1.0), but ints, bools and strings kept: park_steps,
            # terminate_on_success, success_rule (ParkingConfig checks every type)
            parsed.append((frac, {str(k): (float(v) if type(v) is float else v) for k, v in stage[1].items()}))
        self.stages = sorted(parsed, key=lambda s: s[0])
        self.applied = -1  #: index of the stage in force (-1: none yet)

    def _stage(self) -> int:
        frac = self.model.num_timesteps / max(int(getattr(self.model, "_total_timesteps", 0)), 1)
        return max((i for i, (f, _) in enumerate(self.stages) if frac >= f), default=-1)

    def _update(self) -> None:
        idx = self._stage()
        if idx >= 0 and idx != self.applied:
            self.applied = idx
            self.training_env.env_method("set_config", **self.stages[idx][1])
            if self.verbose > 0:
                print(f"[curriculum] step {self.model.num_timesteps}: {self.stages[idx][1]}")

    def _on_training_start(self) -> None:
        self._update()

    def _on_step(self) -> bool:
        self._update()
        return True
