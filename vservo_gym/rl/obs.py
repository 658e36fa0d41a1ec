"""How a raw ``vservo/Parking-v1`` observation becomes an agent's flat input: :class:`ObsSpec`
(the layout, JSON-serializable: it is stored in an agent's sidecar), :class:`CommandTracker`
(the robot's applied command, one of the inputs) and :class:`ParkingRLWrapper` (a single env
with flat observations and ``[-1, 1]^2`` actions).  No torch, no Stable-Baselines3.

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
state (optional)      8        ``state_obs: true``: the planner's filtered metric estimate of the
                               pose from the same frames and the applied commands
                               (:class:`~vservo_gym.rl.state.StateTracker`): ``x, y`` (m), ``sin h,
                               cos h``, ``log(|p| + 1 cm)``, 30 x its terminal band (m) and ``p / |p|``
====================  =======  ==============================================================

Actions: the agent acts in ``[-1, 1]^2``; ``(v, w) = action * (v_max, w_max)``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from vservo_gym.rl.motion import MotionTracker
from vservo_gym.rl.state import STATE_DIM, StateTracker
from vservo_gym.core import fields as F
from vservo_gym.sim import ParkingConfig
from vservo_gym.sim.kinematics import RobotLimits, limit_command
from vservo_gym.vision import checks

__all__ = ["ObsSpec", "CommandTracker", "AgentInputs", "ParkingRLWrapper"]


@F.specified()
@dataclass(frozen=True)
class ObsSpec:
    """How a raw dict observation becomes the agent's 1-D vector (JSON-serializable; a
    sidecar is user input, so every field is checked from its spec: the limits and ``dt``
    accept what :class:`RobotLimits` and :class:`ParkingConfig` accept).

    {spec_table}
    """

    n_features: int = F.same_as(ParkingConfig, "n_features")
    command: bool = F.boolean(True)
    v_max: float = F.same_as(RobotLimits, "v_max", 1.0)
    w_max: float = F.same_as(RobotLimits, "w_max", 1.0)
    a_v_max: float = F.same_as(RobotLimits, "a_v_max", 0.5)
    a_w_max: float = F.same_as(RobotLimits, "a_w_max", float(np.deg2rad(100.0)))
    dt: float = F.same_as(ParkingConfig, "dt", 0.1)
    #: > 0: append sign(e) * log1p(|e| / log_diff) of e = features - desired
    log_diff: float = F.real(0.0, 0.0, 10.0, doc="0: off")
    motion: bool = F.boolean(False)  #: append the 4 motion-estimate entries (:class:`MotionTracker`)
    #: action dead band: a normalized action within +-deadband of 0 commands exactly 0, the rest is
    #: rescaled to keep [-1, 1] (so a deterministic policy can stop, as v1's parked success needs)
    deadband: float = F.real(0.0, 0.0, 0.5)
    #: append the planner's filtered pose estimate (:class:`~vservo_gym.rl.state.StateTracker`, 8 entries)
    state: bool = F.boolean(False)

    def __post_init__(self) -> None:  # a sidecar is user input: every field checked, stored canonical
        F.validate(self)

    @classmethod
    def from_env_kwargs(cls, env_kwargs: dict[str, Any] | None = None, command: bool = True, log_diff: float = 0.0,
                        motion: bool = False) -> "ObsSpec":
        """Spec for ``gym.make("vservo/Parking-v1", **env_kwargs)`` (limits and dt from its config)."""
        kw = {k: v for k, v in dict(env_kwargs or {}).items() if k not in ("max_episode_steps", "render_mode")}
        return cls.from_parking_config(ParkingConfig.from_kwargs(**kw), command, log_diff, motion)

    @classmethod
    def from_parking_config(cls, cfg: ParkingConfig, command: bool = True, log_diff: float = 0.0, motion: bool = False) -> "ObsSpec":
        """Spec for an env built on ``cfg`` (e.g. ``envs.unwrapped.config`` of a native vector env)."""
        lim = cfg.limits
        return cls(cfg.num_features, command, lim.v_max, lim.w_max, lim.a_v_max, lim.a_w_max, cfg.dt, float(log_diff), bool(motion))

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> "ObsSpec":
        """Spec of a training config block (keys ``env_kwargs``, ``command_obs``, ``obs_log_diff``, ``motion_obs``)."""
        spec = cls.from_env_kwargs(config.get("env_kwargs"), checks.boolean(config.get("command_obs", True), "command_obs"),
                                   checks.real(config.get("obs_log_diff", 0.0), "obs_log_diff", 0, 10),
                                   checks.boolean(config.get("motion_obs", False), "motion_obs"))
        return dataclasses.replace(spec, deadband=checks.real(config.get("action_deadband", 0.0), "action_deadband", 0, 0.5),
                                   state=checks.boolean(config.get("state_obs", False), "state_obs"))

    @property
    def dim(self) -> int:
        return ((9 if self.log_diff > 0 else 7) * self.n_features + (2 if self.command else 0) + (4 if self.motion else 0)
                + (STATE_DIM if self.state else 0))

    def to_command(self, action: np.ndarray) -> np.ndarray:
        """``(v, w)`` in env units (float32, ``(..., 2)``) of normalized actions: clipped to
        ``[-1, 1]``, through the dead band, times :attr:`scale`."""
        a = np.clip(np.asarray(action, np.float32), -1.0, 1.0)
        if self.deadband > 0:
            d = np.float32(self.deadband)
            a = np.sign(a) * np.maximum(np.abs(a) - d, 0) / (1 - d)
        return (a * self.scale).astype(np.float32)

    def to_action(self, command: np.ndarray) -> np.ndarray:
        """The normalized action whose :meth:`to_command` is ``command`` (env units): a zero
        command maps to 0, the middle of the dead band; an imitation label in the action space."""
        a = np.clip(np.asarray(command, np.float64) / self.scale, -1.0, 1.0)
        if self.deadband > 0:
            a = np.where(a == 0, 0.0, np.sign(a) * (np.abs(a) * (1 - self.deadband) + self.deadband))
        return a.astype(np.float32)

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
            o += 4
        if self.state:  # y, sin h and the direction's y flip
            sign[o + 1] = sign[o + 2] = sign[o + 7] = -1.0
        return sign

    def space(self) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, (self.dim,), dtype=np.float32)

    def flatten(self, obs: dict[str, np.ndarray], command: np.ndarray | None = None, motion: np.ndarray | None = None,
                state: np.ndarray | None = None) -> np.ndarray:
        """``(B, dim)`` float32 from a batched raw observation (``features`` ``(B, N, 2)``),
        the applied commands ``(B, 2)`` in env units (ignored unless ``self.command``), the
        motion entries ``(B, 4)`` of a :class:`MotionTracker` (ignored unless ``self.motion``)
        and the state entries of a :class:`~vservo_gym.rl.state.StateTracker` (ignored unless ``self.state``)."""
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
        if self.state:
            if state is None:
                raise ValueError(f"this ObsSpec has state=True: pass the (B, {STATE_DIM}) entries of a StateTracker")
            parts.append(np.asarray(state, np.float32).reshape(B, STATE_DIM))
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


class AgentInputs:
    """An agent's flat inputs over a batch of envs, with the memory they need: the last applied
    command (:class:`CommandTracker`), the motion estimate (:class:`MotionTracker`), the
    planner's state estimate (:class:`~vservo_gym.rl.state.StateTracker`) and the
    episode clock (``clock=True``: ``min(t, 100 s) / 100 s`` appended), each reset where
    ``episode_start`` says an episode starts.  Evaluation (:class:`vservo_gym.rl.zoo.Agent`,
    :class:`vservo_gym.rl.bc.BCAgent`) and the imitation collector use this one object, so a
    student is trained on exactly the inputs it sees when it is evaluated; the training adapters
    (:class:`vservo_gym.rl.sb3.SB3VecEnv`, :class:`ParkingRLWrapper`) use it too.

    Per call: ``flat = inputs(obs, episode_start)`` (batched raw observation), then
    ``inputs.act(action)`` with the action executed (env units), which advances the command
    and the clock.
    """

    def __init__(self, spec: ObsSpec, num_envs: int, clock: bool = False) -> None:
        self.spec, self.clock, self.num_envs = spec, bool(clock), int(num_envs)
        self.command = CommandTracker(spec, self.num_envs)
        self.motion = MotionTracker(self.num_envs)
        self.state = StateTracker(self.num_envs, spec.dt, spec.limits) if spec.state else None
        self.t = np.zeros(self.num_envs)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start episodes in the envs of ``mask`` (all if None)."""
        self.command.reset(mask)
        self.motion.reset(mask)
        if self.state is not None:
            self.state.reset(mask)
        if mask is None:
            self.t[:] = 0.0
        else:
            self.t[np.asarray(mask, dtype=bool)] = 0.0

    def __call__(self, obs: dict[str, np.ndarray], episode_start: Any = None) -> np.ndarray:
        """``(B, dim)`` float32 inputs for a batched raw observation; ``episode_start``: bool or
        ``(B,)`` flags of the envs whose episode starts with this observation."""
        if episode_start is not None:
            start = np.broadcast_to(np.asarray(episode_start, dtype=bool).reshape(-1), (self.num_envs,))
            if start.any():
                self.reset(start)
        motion = self.motion.update(obs) if self.spec.motion else None
        state = self.state.update(obs) if self.state is not None else None
        flat = self.spec.flatten(obs, self.command.command, motion, state)
        return self._with_clock(flat, self.t)

    def peek(self, obs: dict[str, np.ndarray], idx: np.ndarray) -> np.ndarray:
        """The inputs of envs ``idx`` for ``obs`` (their rows), changing nothing (terminal observations;
        the state entries are those of the last frame: the filter is not stepped on a frame whose
        action the env ignores)."""
        idx = np.asarray(idx, dtype=np.intp)
        motion = self.motion.peek(obs, idx) if self.spec.motion else None
        state = self.state.peek(idx) if self.state is not None else None
        return self._with_clock(self.spec.flatten(obs, self.command.command[idx], motion, state), self.t[idx])

    def act(self, action_env: np.ndarray) -> None:
        """The actions executed (env units, ``(B, 2)``): the command and the clock advance."""
        self.command.update(action_env)
        if self.state is not None:
            self.state.executed(self.command.command)
        self.t = self.t + self.spec.dt

    def _with_clock(self, flat: np.ndarray, t: np.ndarray) -> np.ndarray:
        if not self.clock:
            return flat
        return np.concatenate([flat, (np.minimum(t, 100.0) / 100.0).astype(np.float32)[:, None]], axis=1)


class ParkingRLWrapper(gym.Wrapper):
    """Single-env wrapper: flat observation (:class:`ObsSpec`) and ``[-1, 1]^2`` actions."""

    def __init__(self, env: gym.Env, spec: ObsSpec) -> None:
        super().__init__(env)
        self.obs_spec = spec
        self.observation_space = spec.space()
        self.action_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self._inputs = AgentInputs(spec, 1)

    def _flat(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        batch = {k: np.asarray(v)[None] for k, v in obs.items()}
        return self._inputs(batch)[0]

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._inputs.reset()
        return self._flat(obs), info

    def step(self, action):
        a = self.obs_spec.to_command(np.asarray(action, np.float32).reshape(2))
        self._inputs.act(a)
        obs, r, term, trunc, info = self.env.step(a)
        return self._flat(obs), r, term, trunc, info
