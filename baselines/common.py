"""Shared pieces of the RL baselines: observation flattening, action scaling, the SB3
``VecEnv`` adapter over the native vector env, domain randomization and env factories.

What the agent sees (nothing privileged: exactly what :class:`vservo_gym.policies.AnalyticPolicy`
gets, plus the robot's own last command):

====================  =======  ==============================================================
block                 size     meaning
====================  =======  ==============================================================
features              2N       current normalized image coordinates (0 where not visible)
visible               N        1 where measured this frame
desired               2N       the desired image
features - desired    2N       masked by ``visible`` (0 where not visible)
log-scaled error      2N       optional (``obs_log_diff: s``): sign(e) log(1 + |e| / s), e the row above
command (optional)    2        the last command ``(v / v_max, w / w_max)`` as the robot applied
                               it: the agent's own action passed through the known speed and
                               acceleration limits (:func:`vservo_gym.sim.kinematics.limit_command`)
motion (optional)     4        ``motion_obs: true``: the paper's motion estimate computed from the
                               rows above (:class:`MotionTracker`): heading ``h = -theta``, the
                               direction ``c / |c|`` of the camera's position in ``F*`` (scale-free;
                               :func:`~vservo_gym.vision.estimation.pose_from_motion`) and 1 where
                               the estimate is fresh (0: held from the last good frame)
====================  =======  ==============================================================

Actions: the agent acts in ``[-1, 1]^2``; ``(v, w) = action * (v_max, w_max)``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import vservo_gym  # noqa: F401  (registers the envs)
from vservo_gym.sim.kinematics import RobotLimits, limit_command
from vservo_gym.sim import ParkingConfig
from vservo_gym.vision import checks

from vservo_gym.envs.benchmark import TEST_SEED, TRAIN_SEED as BENCH_TRAIN_SEED, VALIDATION_SEED

from .motion import MotionTracker

__all__ = [
    "ObsSpec",
    "CommandTracker",
    "MotionTracker",
    "ParkingRLWrapper",
    "DomainRandomization",
    "SB3VecEnv",
    "make_train_env",
    "make_eval_env",
    "TRAIN_SEED",
    "EVAL_SEED",
    "TEST_SEED",
]

TRAIN_SEED = BENCH_TRAIN_SEED  #: training envs are seeded ``seed + i``
EVAL_SEED = VALIDATION_SEED  #: validation during training (checkpoint selection); reports use TEST_SEED


@dataclass(frozen=True)
class ObsSpec:
    """How a raw dict observation becomes the agent's 1-D vector (JSON-serializable)."""

    n_features: int
    command: bool = True
    v_max: float = 1.0
    w_max: float = 1.0
    a_v_max: float = 0.5
    a_w_max: float = float(np.deg2rad(100.0))
    dt: float = 0.1
    log_diff: float = 0.0  #: > 0: append sign(e) * log1p(|e| / log_diff) of e = features - desired
    motion: bool = False  #: append the 4 motion-estimate entries (:class:`MotionTracker`)

    def __post_init__(self) -> None:  # a sidecar is user input: every field checked, stored canonical
        checks.put(self, "n_features", checks.integer(self.n_features, "n_features", 2, 64))
        for name in ("command", "motion"):
            checks.put(self, name, checks.boolean(getattr(self, name), name))
        checks.put(self, "v_max", checks.real(self.v_max, "v_max", 0, 10, low_open=True, unit="m/s"))
        checks.put(self, "w_max", checks.real(self.w_max, "w_max", 0, 20, low_open=True, unit="rad/s"))
        for name in ("a_v_max", "a_w_max"):
            checks.put(self, name, checks.real(getattr(self, name), name, 0, 1000, low_open=True, inf_ok=True))
        checks.put(self, "dt", checks.real(self.dt, "dt", 0, 1, low_open=True, unit="seconds"))
        checks.put(self, "log_diff", checks.real(self.log_diff, "log_diff", 0, 10))

    @classmethod
    def from_env_kwargs(cls, env_kwargs: dict[str, Any] | None = None, command: bool = True, log_diff: float = 0.0,
                        motion: bool = False) -> "ObsSpec":
        """Spec for ``gym.make("vservo/Parking-v0", **env_kwargs)`` (limits and dt from its config)."""
        kw = {k: v for k, v in dict(env_kwargs or {}).items() if k not in ("max_episode_steps", "render_mode")}
        cfg = ParkingConfig.from_kwargs(**kw)
        lim = cfg.limits
        return cls(cfg.num_features, command, lim.v_max, lim.w_max, lim.a_v_max, lim.a_w_max, cfg.dt, float(log_diff), bool(motion))

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> "ObsSpec":
        """Spec of a training config block (keys ``env_kwargs``, ``command_obs``, ``obs_log_diff``, ``motion_obs``)."""
        return cls.from_env_kwargs(config.get("env_kwargs"), checks.boolean(config.get("command_obs", True), "command_obs"),
                                   checks.real(config.get("obs_log_diff", 0.0), "obs_log_diff", 0, 10),
                                   checks.boolean(config.get("motion_obs", False), "motion_obs"))

    @property
    def dim(self) -> int:
        return (9 if self.log_diff > 0 else 7) * self.n_features + (2 if self.command else 0) + (4 if self.motion else 0)

    @property
    def scale(self) -> np.ndarray:
        """Multiply a ``[-1, 1]`` action by this to get ``(v, w)`` in m/s, rad/s."""
        return np.array([self.v_max, self.w_max], dtype=np.float32)

    @property
    def limits(self) -> RobotLimits:
        return RobotLimits(self.v_max, self.w_max, self.a_v_max, self.a_w_max)

    def mirror_sign(self) -> np.ndarray:
        """``(dim,)`` +-1: the flat observation of the scene mirrored about the goal's x-axis
        (``y -> -y``, heading and ``w`` negated) is ``flat * mirror_sign``: the horizontal
        image coordinate of features, desired features and errors and the last ``w`` flip."""
        N, sign = self.n_features, np.ones(self.dim, np.float32)
        sign[0 : 2 * N : 2] = -1.0  # features
        o = 3 * N  # visibility unchanged
        for _ in range(3 if self.log_diff > 0 else 2):  # desired, error (, log error)
            sign[o : o + 2 * N : 2] = -1.0
            o += 2 * N
        if self.command:
            sign[o + 1] = -1.0
            o += 2
        if self.motion:  # heading and the lateral direction flip
            sign[o] = sign[o + 2] = -1.0
        return sign

    def space(self) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, (self.dim,), dtype=np.float32)

    def flatten(self, obs: dict[str, np.ndarray], command: np.ndarray | None = None, motion: np.ndarray | None = None) -> np.ndarray:
        """``(B, dim)`` float32 from a batched raw observation (``features`` ``(B, N, 2)``),
        the applied commands ``(B, 2)`` in env units (ignored unless ``self.command``) and the
        motion entries ``(B, 4)`` of a :class:`MotionTracker` (ignored unless ``self.motion``)."""
        f = np.asarray(obs["features"], dtype=np.float32)
        B = f.shape[0]
        vis = np.asarray(obs["visible"], dtype=np.float32).reshape(B, -1)
        d = np.asarray(obs["desired"], dtype=np.float32).reshape(B, -1, 2)
        f = f.reshape(B, -1, 2) * vis[..., None]
        e = ((f - d) * vis[..., None]).reshape(B, -1)
        parts = [f.reshape(B, -1), vis, d.reshape(B, -1), e]
        if self.log_diff > 0:  # magnifies small image errors (precision near the goal)
            parts.append(np.sign(e) * np.log1p(np.abs(e) / self.log_diff))
        if self.command:
            c = np.zeros((B, 2), np.float32) if command is None else np.asarray(command, np.float32).reshape(B, 2)
            parts.append(c / self.scale)
        if self.motion:
            if motion is None:
                raise ValueError("this ObsSpec has motion=True: pass the (B, 4) entries of a MotionTracker")
            parts.append(np.asarray(motion, np.float32).reshape(B, 4))
        return np.concatenate(parts, axis=1).astype(np.float32)


class CommandTracker:
    """The robot's applied command per env: actions (env units) through the known limits."""

    def __init__(self, spec: ObsSpec, num_envs: int) -> None:
        self.spec, self.limits = spec, spec.limits
        self.command = np.zeros((num_envs, 2))

    def reset(self, mask: np.ndarray | None = None) -> None:
        if mask is None:
            self.command[:] = 0.0
        else:
            self.command[np.asarray(mask, dtype=bool)] = 0.0

    def update(self, action_env: np.ndarray) -> np.ndarray:
        self.command = limit_command(np.asarray(action_env, np.float64).reshape(-1, 2), self.command, self.limits, self.spec.dt)
        return self.command


class ParkingRLWrapper(gym.Wrapper):
    """Single-env wrapper: flat observation (:class:`ObsSpec`) and ``[-1, 1]^2`` actions."""

    def __init__(self, env: gym.Env, spec: ObsSpec) -> None:
        super().__init__(env)
        self.obs_spec = spec
        self.observation_space = spec.space()
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self._cmd = CommandTracker(spec, 1)
        self._motion = MotionTracker(1)

    def _flat(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        batch = {k: np.asarray(v)[None] for k, v in obs.items()}
        motion = self._motion.update(batch) if self.obs_spec.motion else None
        return self.obs_spec.flatten(batch, self._cmd.command, motion)[0]

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._cmd.reset()
        self._motion.reset()
        return self._flat(obs), info

    def step(self, action):
        a = np.clip(np.asarray(action, np.float32).reshape(2), -1.0, 1.0) * self.obs_spec.scale
        self._cmd.update(a)
        obs, r, term, trunc, info = self.env.step(a)
        return self._flat(obs), r, term, trunc, info


class DomainRandomization(gym.Wrapper):
    """Draw config fields uniformly per episode, e.g. ``{"noise_px": (0, 1), "dropout": (0, 0.2)}``.

    At each reset the frozen :class:`~vservo_gym.sim.ParkingConfig` is rebuilt with
    ``dataclasses.replace`` and assigned to ``env.unwrapped.config`` (the simulator's ``cfg``:
    it reads ``noise_px``/``dropout``/... from it
    at every measurement).  Only fields that do not change shapes are allowed (not
    ``scene``, ``n_features``, ``camera``).  For the native vector env all envs share one
    config, so DR runs on SB3's ``DummyVecEnv`` of wrapped single envs.
    """

    FORBIDDEN = ("scene", "n_features", "camera", "random_spec")

    def __init__(self, env: gym.Env, ranges: dict[str, Sequence[float]]) -> None:
        super().__init__(env)
        valid = {f.name for f in dataclasses.fields(ParkingConfig)}
        for k, rng in ranges.items():
            if k not in valid or k in self.FORBIDDEN:
                raise ValueError(f"domain randomization of {k!r} not supported; use fields of ParkingConfig except {self.FORBIDDEN}")
            if len(rng) != 2 or not rng[0] <= rng[1]:
                raise ValueError(f"range of {k!r} must be (low, high) with low <= high, got {rng!r}")
        self.ranges = {k: (float(a), float(b)) for k, (a, b) in ranges.items()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        base = self.env.unwrapped
        if seed is not None:
            self._dr_rng = np.random.default_rng([seed, 0xD0])
        elif not hasattr(self, "_dr_rng"):
            self._dr_rng = np.random.default_rng()
        values = {k: self._dr_rng.uniform(a, b) for k, (a, b) in self.ranges.items()}
        for k in ("latency_steps", "lost_steps", "min_visible"):
            if k in values:
                values[k] = int(round(values[k]))
        cfg = dataclasses.replace(base.config, **values)
        base.config = cfg
        return self.env.reset(seed=seed, options=options)


try:  # the adapter needs SB3; the rest of this module does not
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv as _SB3VecEnvBase
except ImportError:  # pragma: no cover
    _SB3VecEnvBase = object  # type: ignore[assignment,misc]


def _tri(a: np.ndarray) -> np.ndarray:
    """|a| folded to [0, pi/2] (angle of a line, forward or backward): continuous."""
    return np.abs(np.mod(a + np.pi / 2, np.pi) - np.pi / 2)


def parking_potential(pose: np.ndarray, k: float = 0.5, r0: float = 0.1) -> np.ndarray:
    """Training-only potential for nonholonomic parking from the TRUE pose ``(B, 3)`` in the
    goal frame (a Lyapunov-style function of the polar coordinates of Aicardi et al.):
    ``rho + k * (w * (tri(alpha) + tri(theta_p)) + (1 - w) * |h|)`` with ``rho`` the distance,
    ``theta_p = atan2(-y, -x)`` the direction to the goal, ``alpha = theta_p - h`` the bearing,
    ``tri`` the angle of a line (forward and backward approaches alike) and ``w = rho /
    (rho + r0)`` (far: approach direction and bearing; near the goal: heading).  Unlike the
    env's ``rho + 0.5 |h|`` it rewards turning towards the goal line to remove a lateral offset."""
    x, y, h = pose[:, 0], pose[:, 1], np.arctan2(np.sin(pose[:, 2]), np.cos(pose[:, 2]))
    rho = np.hypot(x, y)
    tp = np.arctan2(-y, -x)
    w = rho / (rho + r0)
    return rho + k * (w * (_tri(tp - h) + _tri(tp)) + (1.0 - w) * np.abs(h))


class SB3VecEnv(_SB3VecEnvBase):  # type: ignore[misc,valid-type]
    """Stable-Baselines3 ``VecEnv`` over :class:`vservo_gym.envs.vector.ParkingVectorEnv`.

    The native env runs in ``same_step`` autoreset mode; a done env's last observation is
    ``infos[i]["terminal_observation"]`` (flattened) and its last info's scalars
    (``is_success``, ``position_error``, ``heading_error``, ``failure``) are in ``infos[i]``;
    ``infos[i]["TimeLimit.truncated"]`` marks truncation.  ``seed(s)`` makes the next
    ``reset()`` seed env ``i`` with ``s + i``, exactly like ``DummyVecEnv`` of single envs.
    """

    INFO_KEYS = ("is_success", "position_error", "heading_error", "failure")

    def __init__(self, num_envs: int, spec: ObsSpec | None = None, env_id: str = "vservo/Parking-v0",
                 reward_shaping: dict[str, float] | None = None, **env_kwargs: Any) -> None:
        #: training only: ``{"k": 0.5, "r0": 0.1, "step_cost": 0.0}`` swaps the env's dense
        #: potential for :func:`parking_potential` (computed from the true pose in info)
        self.reward_shaping = dict(reward_shaping) if reward_shaping else None
        self._pose = None
        self.venv = gym.make_vec(
            env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", autoreset_mode="same_step", **env_kwargs
        )
        self.obs_spec = spec or ObsSpec.from_env_kwargs(env_kwargs)
        self.render_mode = None
        super().__init__(num_envs, self.obs_spec.space(), spaces.Box(-1.0, 1.0, (2,), dtype=np.float32))
        self._cmd = CommandTracker(self.obs_spec, num_envs)
        self._motion = MotionTracker(num_envs)
        self._actions = np.zeros((num_envs, 2), np.float32)
        self.env_step_time = 0.0  #: seconds spent in the native env's step (for benchmarks)

    def reset(self) -> np.ndarray:
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        obs, info = self.venv.reset(seed=seeds)
        self._pose = np.array(info["pose"], dtype=np.float64)
        self._reset_seeds()
        self._reset_options()
        self._cmd.reset()
        self._motion.reset()
        return self.obs_spec.flatten(obs, self._cmd.command, self._motion_entries(obs))

    def _motion_entries(self, obs: dict[str, np.ndarray]) -> np.ndarray | None:
        return self._motion.update(obs) if self.obs_spec.motion else None

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.clip(np.asarray(actions, np.float32).reshape(self.num_envs, 2), -1.0, 1.0) * self.obs_spec.scale

    def step_wait(self):
        import time

        self._cmd.update(self._actions)
        t0 = time.perf_counter()
        obs, reward, term, trunc, info = self.venv.step(self._actions)
        self.env_step_time += time.perf_counter() - t0
        done = term | trunc
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done.any():
            final_obs, final_info = info["final_obs"], info["final_info"]
            idx = np.flatnonzero(done)
            last = {k: np.stack([final_obs[i][k] for i in idx]) for k in final_obs[idx[0]]}
            term_motion = self._motion.peek(last, idx) if self.obs_spec.motion else None
            term_flat = self.obs_spec.flatten(last, self._cmd.command[idx], term_motion)
            for j, i in enumerate(idx):
                fi = final_info[i]
                infos[i] = {k: fi[k] for k in self.INFO_KEYS}
                infos[i]["is_success"] = bool(fi["is_success"])
                infos[i]["terminal_observation"] = term_flat[j]
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            self._cmd.reset(done)
            self._motion.reset(done)
        if self.reward_shaping is not None:
            reward = self._shape(reward, info, done)
        flat = self.obs_spec.flatten(obs, self._cmd.command, self._motion_entries(obs))
        return flat, reward.astype(np.float32), done, infos

    def _shape(self, reward: np.ndarray, info: dict[str, Any], done: np.ndarray) -> np.ndarray:
        """``r - (phi_env' - phi_env) ... `` : remove the env's potential difference, add the
        parking potential's, minus ``step_cost``; the success bonus and penalties stay."""
        sh, cfg = self.reward_shaping, self.venv.unwrapped.config
        new_pose = np.array(info["pose"], dtype=np.float64)
        end_pose = new_pose.copy()
        for i in np.flatnonzero(done):
            end_pose[i] = info["final_info"][i]["pose"]
        prev = self._pose if self._pose is not None else end_pose
        if cfg.reward_mode == "dense":
            def env_phi(p: np.ndarray) -> np.ndarray:
                h = np.arctan2(np.sin(p[:, 2]), np.cos(p[:, 2]))
                return np.hypot(p[:, 0], p[:, 1]) + cfg.heading_weight * np.abs(h)

            k, r0 = float(sh.get("k", 0.5)), float(sh.get("r0", 0.1))
            reward = (reward + (env_phi(end_pose) - env_phi(prev))
                      - (parking_potential(end_pose, k, r0) - parking_potential(prev, k, r0)))
        reward = reward - float(sh.get("step_cost", 0.0))
        self._pose = new_pose
        return reward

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


# --------------------------------------------------------------------------- factories
def single_env_fn(
    env_id: str, env_kwargs: dict[str, Any], spec: ObsSpec, dr: dict[str, Sequence[float]] | None = None
) -> Callable[[], gym.Env]:
    """A thunk for ``DummyVecEnv``: ``gym.make`` + optional DR + :class:`ParkingRLWrapper`."""

    def make() -> gym.Env:
        env = gym.make(env_id, **env_kwargs)
        if dr:
            env = DomainRandomization(env, dr)
        return ParkingRLWrapper(env, spec)

    return make


def make_vec_env(
    n_envs: int,
    env_kwargs: dict[str, Any] | None = None,
    seed: int = TRAIN_SEED,
    env_id: str = "vservo/Parking-v0",
    native: bool = True,
    command: bool = True,
    domain_randomization: dict[str, Sequence[float]] | None = None,
    log_diff: float = 0.0,
    reward_shaping: dict[str, float] | None = None,
    motion: bool = False,
):
    """``VecMonitor(SB3VecEnv)`` (native) or ``VecMonitor(DummyVecEnv)`` (fallback, and
    always with domain randomization), seeded ``seed + i`` on the first reset."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

    env_kwargs = dict(env_kwargs or {})
    spec = ObsSpec.from_env_kwargs(env_kwargs, command=command, log_diff=log_diff, motion=motion)
    if native and not domain_randomization and env_id == "vservo/Parking-v0":
        venv = SB3VecEnv(n_envs, spec, env_id, reward_shaping=reward_shaping, **env_kwargs)
    else:
        if reward_shaping:
            raise ValueError("reward_shaping needs the native vector env (no domain randomization)")
        venv = DummyVecEnv([single_env_fn(env_id, env_kwargs, spec, domain_randomization) for _ in range(n_envs)])
    venv.seed(seed)
    return VecMonitor(venv, info_keywords=("is_success",))


def _normalize_kwargs(normalize: bool | dict[str, Any]) -> dict[str, Any] | None:
    if not normalize:
        return None
    kw = {"norm_obs": True, "norm_reward": True, "clip_obs": 10.0, "gamma": 0.99}
    if isinstance(normalize, dict):
        kw.update(normalize)
    return kw


def make_train_env(config: dict[str, Any], seed: int = TRAIN_SEED, env_id: str = "vservo/Parking-v0"):
    """Training VecEnv from one RL-Zoo-style hyperparameter block (keys ``n_envs``,
    ``normalize``, ``env_kwargs``, ``native_vec_env``, ``command_obs``,
    ``domain_randomization``); wrapped in ``VecNormalize`` when ``normalize`` is set."""
    from stable_baselines3.common.vec_env import VecNormalize

    venv = make_vec_env(
        int(config.get("n_envs", 1)),
        config.get("env_kwargs"),
        seed,
        env_id,
        bool(config.get("native_vec_env", True)),
        bool(config.get("command_obs", True)),
        config.get("domain_randomization"),
        float(config.get("obs_log_diff", 0.0)),
        config.get("reward_shaping"),
        bool(config.get("motion_obs", False)),
    )
    kw = _normalize_kwargs(config.get("normalize", False))
    if kw is not None:
        kw.setdefault("gamma", config.get("gamma", 0.99))
        venv = VecNormalize(venv, **kw)
    return venv


def make_eval_env(config: dict[str, Any], n_envs: int = 10, seed: int = EVAL_SEED, env_id: str = "vservo/Parking-v0"):
    """Evaluation VecEnv on held-out seeds (no DR, ``VecNormalize`` frozen: ``training=False``,
    rewards not normalized; its statistics are synced from the training env by SB3)."""
    from stable_baselines3.common.vec_env import VecNormalize

    venv = make_vec_env(
        n_envs, config.get("env_kwargs"), seed, env_id, bool(config.get("native_vec_env", True)), bool(config.get("command_obs", True)),
        log_diff=float(config.get("obs_log_diff", 0.0)), motion=bool(config.get("motion_obs", False)),
    )
    kw = _normalize_kwargs(config.get("normalize", False))
    if kw is not None:
        kw.update(norm_reward=False, training=False)
        venv = VecNormalize(venv, **kw)
    return venv


# --------------------------------------------------------------------------- mirror-equivariant policy
try:
    import torch as _th
    from stable_baselines3.common.policies import ActorCriticPolicy as _ACPolicy
except ImportError:  # pragma: no cover
    _ACPolicy = object  # type: ignore[assignment,misc]


class MirrorPolicy(_ACPolicy):  # type: ignore[misc,valid-type]
    """SB3 actor-critic that is equivariant under the mirror symmetry of the task (the scene
    reflected about the goal's x-axis: ``y, heading, w -> -y, -heading, -w``): the action mean
    is ``(f(o) + M_a f(M_o o)) / 2`` and the value ``(V(o) + V(M_o o)) / 2`` with ``M_o o = o *
    mirror_sign`` (:meth:`ObsSpec.mirror_sign`, applied to the *normalized* observation: the
    VecNormalize means of the flipped entries are ~0 under a symmetric policy) and ``M_a =
    diag(1, -1)``.  An unconstrained policy tends to learn the parking manoeuvre for one side
    of the goal only; this one shares it between both sides."""

    def __init__(self, *args: Any, mirror_sign: Sequence[float] | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if mirror_sign is None:
            raise ValueError("MirrorPolicy needs mirror_sign (ObsSpec.mirror_sign())")
        self.register_buffer("obs_sign", _th.as_tensor(np.asarray(mirror_sign, np.float32)))
        self.register_buffer("act_sign", _th.as_tensor(np.array([1.0, -1.0], np.float32)))

    def _mean_value(self, obs: Any):
        B = obs.shape[0]
        both = _th.cat([obs, obs * self.obs_sign], 0)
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
