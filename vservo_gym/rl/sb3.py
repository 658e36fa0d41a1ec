"""Stable-Baselines3 glue: :class:`SB3VecEnv` (the native vector env as an SB3 ``VecEnv`` with
flat observations), :func:`make_vec_env`, :func:`agent_vec_env` (the VecEnv a loaded agent's
``model`` acts on) and :class:`MirrorPolicy` (the shipped PPO agents' actor-critic).

Imports torch and Stable-Baselines3 (the ``rl`` extra): import this module only where they
are needed; :mod:`vservo_gym.rl` does so on first use of these names.
"""
from __future__ import annotations

import time
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

try:
    import torch as th
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv
except ImportError as exc:  # pragma: no cover - depends on the install
    raise ImportError(f"vservo_gym.rl.sb3 needs the rl extra (pip install 'vservo-gym[rl]'): {exc}") from exc

import vservo_gym  # noqa: F401  (registers the envs)
from vservo_gym.envs.benchmark import TRAIN_SEED
from vservo_gym.envs.vector import ParkingVectorEnv
from vservo_gym.rl.obs import AgentInputs, ObsSpec, ParkingRLWrapper

__all__ = ["SB3VecEnv", "MirrorPolicy", "make_vec_env", "single_env_fn", "agent_vec_env"]


class SB3VecEnv(VecEnv):
    """Stable-Baselines3 ``VecEnv`` over :class:`vservo_gym.envs.vector.ParkingVectorEnv`.

    ``venv``: a native vector env (``gym.make_vec(id, n, vectorization_mode="vector_entry_point")``
    of ``vservo/Parking-v1`` or a benchmark id; the adapter owns it and switches it to
    ``same_step`` autoreset) or a number of envs of ``env_id`` made with ``env_kwargs``.
    ``spec``: the flat observation (default: the env's, with the last command); pass an
    agent's ``spec`` to feed its model.  Actions are ``[-1, 1]^2``, scaled by ``spec.scale``.

    A done env's last observation is ``infos[i]["terminal_observation"]`` (flattened) and its
    last info's scalars (``is_success``, ``position_error``, ``heading_error``, ``failure``)
    are in ``infos[i]``; ``infos[i]["TimeLimit.truncated"]`` marks truncation.  ``seed(s)``
    makes the next ``reset()`` seed env ``i`` with ``s + i``, exactly like ``DummyVecEnv``.
    """

    INFO_KEYS = ("is_success", "position_error", "heading_error", "failure")

    def __init__(self, venv: Any, spec: ObsSpec | None = None, env_id: str = "vservo/Parking-v1", **env_kwargs: Any) -> None:
        if isinstance(venv, (int, np.integer)) and not isinstance(venv, bool):
            venv = gym.make_vec(env_id, num_envs=int(venv), vectorization_mode="vector_entry_point", autoreset_mode="same_step",
                                **env_kwargs)
        elif env_kwargs:
            raise TypeError(f"env kwargs {sorted(env_kwargs)} are for a number of envs, not for an env already made")
        native = getattr(venv, "unwrapped", None)
        if not isinstance(native, ParkingVectorEnv):
            raise TypeError(f"SB3VecEnv needs a number of envs or a ParkingVectorEnv (vectorization_mode='vector_entry_point'), "
                            f"got {type(venv).__name__}")
        if native.autoreset_mode != gym.vector.AutoresetMode.SAME_STEP:
            native.autoreset_mode = gym.vector.AutoresetMode.SAME_STEP
        self.venv = venv
        self.obs_spec = spec if spec is not None else ObsSpec.from_parking_config(native.config)
        if self.obs_spec.n_features != native.config.num_features:
            raise ValueError(f"spec has n_features={self.obs_spec.n_features}, the env {native.config.num_features}")
        self.render_mode = None
        n = native.num_envs
        super().__init__(n, self.obs_spec.space(), spaces.Box(-1.0, 1.0, (2,), dtype=np.float32))
        self._inputs = AgentInputs(self.obs_spec, n)  # the agents' own inputs (evaluation uses the same object)
        self._actions = np.zeros((n, 2), np.float32)
        self.env_step_time = 0.0  #: seconds spent in the native env's step (for benchmarks)

    # hooks for subclasses (training-only reward shaping: baselines/common.py)
    def _on_reset(self, info: dict[str, Any]) -> None:
        """Called with the native env's reset info."""

    def _reward(self, reward: np.ndarray, info: dict[str, Any], done: np.ndarray) -> np.ndarray:
        """The reward returned for a native step (``info``: its info, ``final_info`` of done envs)."""
        return reward

    def reset(self) -> np.ndarray:
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, info = self.venv.reset(seed=seeds)
        self._on_reset(info)
        self._reset_seeds()
        self._reset_options()
        self._inputs.reset()
        return self._inputs(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = self.obs_spec.to_command(np.asarray(actions, np.float32).reshape(self.num_envs, 2))

    def step_wait(self):
        self._inputs.act(self._actions)
        t0 = time.perf_counter()
        obs, reward, term, trunc, info = self.venv.step(self._actions)
        self.env_step_time += time.perf_counter() - t0
        done = term | trunc
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done.any():
            final_obs, final_info = info["final_obs"], info["final_info"]
            idx = np.flatnonzero(done)
            last = {k: np.stack([final_obs[i][k] for i in idx]) for k in final_obs[idx[0]]}
            term_flat = self._inputs.peek(last, idx)
            for j, i in enumerate(idx):
                fi = final_info[i]
                infos[i] = {k: fi[k] for k in self.INFO_KEYS}
                infos[i]["is_success"] = bool(fi["is_success"])
                infos[i]["terminal_observation"] = term_flat[j]
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            self._inputs.reset(done)
        reward = self._reward(reward, info, done)
        flat = self._inputs(obs)
        return flat, np.asarray(reward).astype(np.float32), done, infos

    def close(self) -> None:
        self.venv.close()

    # attribute access: one native env stands for all of them
    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        target = self if attr_name in ("render_mode", "obs_spec") else self.venv.unwrapped
        return [getattr(target, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.venv.unwrapped, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        out = getattr(self.venv.unwrapped, method_name)(*method_args, **method_kwargs)
        return [out for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self):  # pragma: no cover - rendering is done by the single env
        return [None for _ in range(self.num_envs)]


def single_env_fn(env_id: str, env_kwargs: dict[str, Any], spec: ObsSpec,
                  wrapper: Callable[[gym.Env], gym.Env] | None = None) -> Callable[[], gym.Env]:
    """A thunk for ``DummyVecEnv``: ``gym.make`` + optional ``wrapper`` + :class:`ParkingRLWrapper`."""

    def make() -> gym.Env:
        env = gym.make(env_id, **env_kwargs)
        return ParkingRLWrapper(wrapper(env) if wrapper is not None else env, spec)

    return make


def _has_native(env_id: str) -> bool:
    return gym.spec(env_id).vector_entry_point is not None


def make_vec_env(n_envs: int, env_kwargs: dict[str, Any] | None = None, seed: int = TRAIN_SEED, env_id: str = "vservo/Parking-v1",
                 native: bool = True, command: bool = True, log_diff: float = 0.0, motion: bool = False,
                 spec: ObsSpec | None = None):
    """``VecMonitor(SB3VecEnv)`` (native, where ``env_id`` has a vector entry point) or
    ``VecMonitor(DummyVecEnv)`` of :class:`ParkingRLWrapper` single envs, seeded ``seed + i``
    on the first reset.  ``spec`` (default: from ``env_kwargs``, ``command``, ``log_diff``,
    ``motion``) is the flat observation."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    env_kwargs = dict(env_kwargs or {})
    if spec is None:
        spec = ObsSpec.from_env_kwargs(env_kwargs, command=command, log_diff=log_diff, motion=motion)
    if native and _has_native(env_id):
        venv = SB3VecEnv(n_envs, spec, env_id, **env_kwargs)
    else:
        venv = DummyVecEnv([single_env_fn(env_id, env_kwargs, spec) for _ in range(n_envs)])
    venv.seed(seed)
    return VecMonitor(venv, info_keywords=("is_success",))


def agent_vec_env(agent: Any, venv: Any = 1):
    """The VecEnv that ``agent.model`` (an :class:`~vservo_gym.rl.zoo.Agent`'s SB3 model) acts
    on: ``VecMonitor(SB3VecEnv(venv, agent.spec))``, in a frozen ``VecNormalize``
    (``training=False``, rewards not normalized) holding the agent's observation statistics
    when it has them.  ``venv``: a native vector env, or a number of envs of the agent's
    ``env_id`` and ``env_kwargs``.  For SB3 tools such as ``evaluate_policy(agent.model, ...)``."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    if isinstance(venv, (int, np.integer)) and not isinstance(venv, bool):
        venv = SB3VecEnv(int(venv), agent.spec, agent.env_id, **agent.env_kwargs)
    else:
        venv = SB3VecEnv(venv, agent.spec)
    out = VecMonitor(venv, info_keywords=("is_success",))
    rms = getattr(agent, "obs_rms", None)
    if rms is None:
        return out
    vn = VecNormalize(out, training=False, norm_obs=True, norm_reward=False, clip_obs=float(rms.get("clip_obs", 10.0)),
                      epsilon=float(rms.get("epsilon", 1e-8)))
    vn.obs_rms.mean = np.asarray(rms["mean"], np.float64).copy()
    vn.obs_rms.var = np.asarray(rms["var"], np.float64).copy()
    return vn


class MirrorPolicy(ActorCriticPolicy):
    """SB3 actor-critic that is equivariant under the mirror symmetry of the task (the scene
    reflected about the goal's x-axis: ``y, heading, w -> -y, -heading, -w``): the action mean
    is ``(f(o) + M_a f(M_o o)) / 2`` and the value ``(V(o) + V(M_o o)) / 2`` with ``M_o o = o *
    mirror_sign`` (:meth:`ObsSpec.mirror_sign`, applied to the *normalized* observation: the
    VecNormalize means of the flipped entries are ~0 under a symmetric policy) and ``M_a =
    diag(1, -1)``.  An unconstrained policy tends to learn the parking manoeuvre for one side
    of the goal only; this one shares it between both sides.

    ``mirror_sign`` defaults to the observation space's ``obs_spec.mirror_sign()`` when the
    space carries its :class:`ObsSpec` (:class:`vservo_gym.rl.zoo_compat.ObsSpecBox`, the RL
    Zoo wrapper's space): RL Zoo builds it as ``policy: vservo_gym.rl.sb3.MirrorPolicy``."""

    def __init__(self, *args: Any, mirror_sign: Sequence[float] | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if mirror_sign is None and getattr(self.observation_space, "obs_spec", None) is not None:
            mirror_sign = self.observation_space.obs_spec.mirror_sign()
        if mirror_sign is None:
            raise ValueError("MirrorPolicy needs mirror_sign (ObsSpec.mirror_sign()) or an observation space with an obs_spec")
        self.register_buffer("obs_sign", th.as_tensor(np.asarray(mirror_sign, np.float32)))
        self.register_buffer("act_sign", th.as_tensor(np.array([1.0, -1.0], np.float32)))

    def _mean_value(self, obs: Any):
        B = obs.shape[0]
        both = th.cat([obs, obs * self.obs_sign], 0)
        features = self.extract_features(both)
        if self.share_features_extractor:
            latent_pi, latent_vf = self.mlp_extractor(features)
        else:
            pi_f, vf_f = features
            latent_pi, latent_vf = self.mlp_extractor.forward_actor(pi_f), self.mlp_extractor.forward_critic(vf_f)
        mean, value = self.action_net(latent_pi), self.value_net(latent_vf)
        return 0.5 * (mean[:B] + mean[B:] * self.act_sign), 0.5 * (value[:B] + value[B:])

    def _dist(self, mean: Any):
        return self.action_dist.proba_distribution(mean, self.log_std)

    def forward(self, obs: Any, deterministic: bool = False):
        mean, value = self._mean_value(obs)
        dist = self._dist(mean)
        actions = dist.get_actions(deterministic=deterministic)
        log_prob = dist.log_prob(actions)
        return actions.reshape((-1, *self.action_space.shape)), value, log_prob

    def evaluate_actions(self, obs: Any, actions: Any):
        mean, value = self._mean_value(obs)
        dist = self._dist(mean)
        return value, dist.log_prob(actions), dist.entropy()

    def get_distribution(self, obs: Any):
        return self._dist(self._mean_value(obs)[0])

    def predict_values(self, obs: Any):
        return self._mean_value(obs)[1]
