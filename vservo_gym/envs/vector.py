"""Native batched vector env of ``vservo/Parking-v1`` (Gymnasium 1.x ``VectorEnv``)."""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from vservo_gym import MAX_EPISODE_STEPS
from vservo_gym.sim import FAILURE_NAMES, ParkingConfig, ParkingSim
from vservo_gym.sim import kernel as K
from vservo_gym.sim.params import REWARD_TERMS
from vservo_gym.sim.randomize import check_overrides, config_with
from vservo_gym.envs.observation import ObservationConfig, Observer
from vservo_gym.envs.parking import check_options, check_render_mode, make_spaces
from vservo_gym.vision import checks

__all__ = ["ParkingVectorEnv", "MAX_ENVS"]

MAX_ENVS = 100_000  #: the most envs of one vector env (the state alone is 8 (17 + 12 N) bytes per env)

_INFO_KEYS = ("pose", "position_error", "heading_error", "n_visible", "is_success", "failure", "time", "effort", "command",
              "reached", "parked", "time_to_reach", "time_to_park", "reward_terms")
_TERMS = tuple((t, getattr(K.F, f"term_{t}")) for t in REWARD_TERMS)  # (name, output row) of the reward's terms
_FAILURE_STR = np.asarray(FAILURE_NAMES)  # fixed-width str: indexing is 5x cheaper than objects


def _autoreset_mode(value: Any) -> AutoresetMode:
    names = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP}
    mode = names.get(value, value) if isinstance(value, str) else value
    if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, "NextStep", "SameStep"):
        raise ValueError(f"autoreset_mode must be NEXT_STEP or SAME_STEP, got {value!r}")
    return AutoresetMode(mode)


class ParkingVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`~vservo_gym.envs.parking.ParkingEnv` in one
    :class:`~vservo_gym.sim.ParkingSim`.

    * The single env's compiled kernel (:mod:`vservo_gym.sim.kernel`), looped over the envs
      (on all cores from 64 envs); observations are the single env's stacked on a leading
      axis; ``infos`` hold the single env's keys as arrays, with ``_key`` masks.
    * Autoreset as Gymnasium 1.x's default (``AutoresetMode.NEXT_STEP``): the step after an
      env terminates or truncates resets it, ignores its action and returns its first
      observation with reward 0.  ``autoreset_mode=AutoresetMode.SAME_STEP`` (or
      ``"same_step"``) resets in the same step and puts the last observation and info in
      ``info["final_obs"]``, ``info["final_info"]`` (what SB3's VecEnvs expect).
    * ``reset(seed=s)`` seeds env ``i`` with ``s + i`` (as ``SyncVectorEnv`` does), and every
      env draws its randomness from its own generator, so env ``i`` reproduces exactly the
      single env reset with seed ``s + i`` under the same actions.
    * Per-env parameters (gymnax's per-env ``EnvParams``): every env has its own row of
      kernel parameters; :meth:`set_env_config` sets those of chosen envs from config
      overrides, and ``randomize={"noise_px": (0.0, 1.0), ...}`` draws each env's values at
      each episode start from its episode key (:mod:`vservo_gym.sim.randomize`), the draws in
      ``info["params"]``; env ``i`` then still follows the single env seeded ``s + i`` with the
      same config or ``randomize``.
    * Threads: each step runs the kernel's serial or parallel build, whichever was faster
      when last timed on this batch (alternating blocks of each; back to serial as soon as
      the parallel build slows down: :mod:`vservo_gym.sim.threads`), so that other processes
      on the same cores do not make the parallel build's busy-waiting threads slower than one
      thread; ``num_threads=1``
      always runs serial, ``num_threads=k`` the parallel build on ``k`` threads.  The choice
      never changes a result.
    * Truncation after ``max_episode_steps`` (default 1000), counted per env.
    * Checked inputs: ``num_envs`` an int in [1, 100000], ``max_episode_steps`` None or an
      int in [1, 10**9], the single env's keywords (``TypeError``/``ValueError`` naming the
      parameter); ``reset(seed=...)`` takes None, an int >= 0 or a list of ``num_envs``
      ints >= 0 or None, ``options`` None or ``{}``; ``step`` before ``reset`` raises
      ``gymnasium.error.ResetNeeded``.

    Example::

        >>> import gymnasium as gym, numpy as np, vservo_gym
        >>> envs = gym.make_vec("vservo/Parking-v1", num_envs=8)
        >>> obs, info = envs.reset(seed=0)
        >>> obs["features"].shape
        (8, 3, 2)
        >>> obs, r, term, trunc, info = envs.step(np.zeros((8, 2), np.float32))
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 10, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        max_episode_steps: int | None = MAX_EPISODE_STEPS,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        randomize: dict[str, tuple[float, float]] | None = None,
        num_threads: int | None = None,
        **kwargs: Any,
    ) -> None:
        mode = _autoreset_mode(autoreset_mode)
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.num_envs = checks.integer(num_envs, "num_envs", 1, MAX_ENVS)
        self.max_episode_steps = None if max_episode_steps is None else checks.integer(
            max_episode_steps, "max_episode_steps", 1, 10**9, unit="or None")
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        observation = ObservationConfig.pop_from(kwargs)
        self.sim = ParkingSim(ParkingConfig.from_kwargs(**kwargs), self.num_envs, self.max_episode_steps,
                              randomize=randomize, num_threads=num_threads)
        self.observer = Observer(observation, self.sim)
        self._pixels = observation.pixels
        self._idx = np.arange(self.num_envs)
        features, self.single_action_space = make_spaces(self.sim)
        self.single_observation_space = self.observer.space(features)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        self._seeded = np.zeros(self.num_envs, dtype=bool)
        self._all = np.ones(self.num_envs, dtype=bool)  # info masks: every env reports every key
        self._masks = {f"_{k}": self._all for k in _INFO_KEYS}
        self._term_masks = {f"_{k}": self._all for k, _ in _TERMS}
        self._no_failure = np.full(self.num_envs, FAILURE_NAMES[0], dtype=_FAILURE_STR.dtype)
        self._next_step = mode == AutoresetMode.NEXT_STEP
        self._started = False  # before the first reset the state is zeros: a step would "collide" at the goal

    @property
    def autoreset_mode(self) -> AutoresetMode:
        """``NEXT_STEP`` or ``SAME_STEP``; assigning one (e.g. an SB3 adapter over an env made
        by ``gym.make_vec``) takes effect at the next ``reset``, which is required first."""
        return self.metadata["autoreset_mode"]

    @autoreset_mode.setter
    def autoreset_mode(self, value: AutoresetMode | str) -> None:
        mode = _autoreset_mode(value)
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self._next_step = mode == AutoresetMode.NEXT_STEP
        self._started = False

    @property
    def config(self) -> ParkingConfig:
        """The :class:`~vservo_gym.sim.ParkingConfig` shared by all envs (the simulator's);
        assigning one (curricula) takes effect at the next reset or step."""
        return self.sim.cfg

    @config.setter
    def config(self, config: ParkingConfig) -> None:
        self.sim.cfg = config

    def set_env_config(self, indices: Any, **overrides: Any) -> None:
        """Give the envs ``indices`` their own parameters (gymnax's per-env ``EnvParams``):
        :attr:`config` with ``overrides`` (config fields, or ``a_v_max``/``a_w_max``), checked
        as a :class:`~vservo_gym.sim.ParkingConfig`; from their next reset or step.  Fields the
        envs share (:data:`vservo_gym.sim.randomize.FIXED_PER_ENV`: ``scene``, ``n_features``,
        ``camera``, ``v_max``, ``w_max``) are refused; ``config = ...`` resets every env to one."""
        check_overrides(overrides)
        self.sim.set_env_configs(indices, config_with(self.sim.cfg, **overrides))

    def env_config(self, i: int) -> ParkingConfig:
        """Env ``i``'s config (its own, with this episode's randomized values)."""
        return self.sim.env_config(i)

    @property
    def observation_config(self) -> ObservationConfig:
        """What the envs observe (:mod:`vservo_gym.envs.observation`)."""
        return self.observer.config

    def _obs(self, last: dict[str, np.ndarray], reset: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Every env's observation; ``reset``: the envs whose episode started in this call."""
        return self.observer.observe(last, self._idx, reset)

    def _info(self, last: dict[str, np.ndarray]) -> dict[str, Any]:
        """The single env's ``info`` keys as per-env arrays (views of the kernel's fresh
        outputs), with Gymnasium's ``_key`` masks."""
        of, ob, oi, pose = last["of"], last["ob"], last["oi"], last["pose"]
        F, B = K.F, K.B
        failure = oi[K.J.failure]
        info = {
            "pose": pose[:, :3], "position_error": of[F.position_error], "heading_error": of[F.heading_error],
            "n_visible": oi[K.J.n_visible], "is_success": ob[B.is_success],
            "failure": _FAILURE_STR[failure] if np.count_nonzero(failure) else self._no_failure.copy(),  # count_nonzero: cheaper than any
            "time": of[F.time], "effort": of[F.effort], "command": pose[:, 3:], "reached": ob[B.reached],
            "parked": ob[B.parked], "time_to_reach": of[F.time_to_reach], "time_to_park": of[F.time_to_park],
            "reward_terms": {**{k: of[r] for k, r in _TERMS}, **self._term_masks}, **self._masks,
        }
        if self.sim.randomize:
            info["params"] = {**{k: v.copy() for k, v in self.sim.drawn.items()},
                              **{f"_{k}": self._all for k in self.sim.drawn}}
            info["_params"] = self._all
        return info

    def _seeds(self, seed: Any) -> list[int | None]:
        """One seed per env from ``reset``'s ``seed``: None, an int (env ``i`` gets ``seed + i``)
        or a sequence of ``num_envs`` ints or Nones."""
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, (Sequence, np.ndarray)) and not isinstance(seed, (str, bytes)):
            if np.ndim(seed) != 1 or len(seed) != self.num_envs:
                raise ValueError(f"reset(seed=list) needs {self.num_envs} seeds, got shape {np.shape(seed)}")
            return [checks.seed(s, f"seed[{i}]") for i, s in enumerate(seed)]
        seed = checks.seed(seed, what=f"None, an int >= 0 or a sequence of {self.num_envs} of them")
        return [seed + i for i in range(self.num_envs)]

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        seeds = self._seeds(seed)
        check_options(options)
        fresh = [i for i, s in enumerate(seeds) if s is not None or not self._seeded[i]]
        for i in fresh:
            if seeds[i] is not None:
                self._rngs[i] = seeding.np_random(seeds[i])[0]
            self._seeded[i] = True
        if fresh:
            self.sim.seed_envs(fresh, [self._rngs[i] for i in fresh])
        last = self.sim.reset_envs(self._idx)
        self._started = True
        return self._obs(last, self._idx), self._info(last)

    def step(self, actions):
        if not self._started:
            raise ResetNeeded("Cannot call ParkingVectorEnv.step() before calling reset()")
        restarted = np.flatnonzero(self.sim.needs_reset) if self._pixels else None
        last = self.sim.step(actions)  # checks dtype and exact shape; envs done last step start their next episode
        reward, terminated, truncated = last["of"][K.F.reward], last["ob"][K.B.terminated], last["ob"][K.B.truncated]
        if self._next_step:
            np.logical_or(terminated, truncated, out=self.sim.needs_reset)
            return self._obs(last, restarted), reward, terminated, truncated, self._info(last)
        done = np.flatnonzero(terminated | truncated)
        info, obs = self._info(last), self._obs(last)
        if done.size:
            info = self._reset_same_step(done, last, info, obs)
            obs = self._restarted_obs(obs, done)
        return obs, reward, terminated, truncated, info

    def _restarted_obs(self, obs: dict[str, np.ndarray], idx: np.ndarray) -> dict[str, np.ndarray]:
        """``obs`` with the envs ``idx``, reset in this step, showing their first observation:
        the kernel's fresh outputs, or (pixel modes) only those envs observed again."""
        if not self._pixels:
            return self._obs(self.sim.last)
        fresh = self.observer.observe(self.sim.last, idx, idx)
        obs = {k: v.copy() for k, v in obs.items()}
        for k, v in fresh.items():
            obs[k][idx] = v
        return obs

    def _reset_same_step(self, idx: np.ndarray, last: dict[str, np.ndarray], info: dict[str, Any],
                         obs: dict[str, np.ndarray]) -> dict[str, Any]:
        """SAME_STEP autoreset: keep the last obs/info of the envs ``idx``, then reset them."""
        final_obs = np.full(self.num_envs, None, dtype=object)
        final_info = np.full(self.num_envs, None, dtype=object)
        keys = [k for k in info if not k.startswith("_")]
        for i in idx:
            final_obs[i] = {k: v[i].copy() for k, v in obs.items()}
            final_info[i] = {k: ({kk: vv[i] for kk, vv in info[k].items() if not kk.startswith("_")}
                                 if isinstance(info[k], dict) else info[k][i]) for k in keys}
        info = self._info(self.sim.reset_envs(idx))
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[idx] = True
        info.update(final_obs=final_obs, _final_obs=mask, final_info=final_info, _final_info=mask)
        return info

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One ``rgb_array`` frame per env (camera image and map, without trails)."""
        if self.render_mode != "rgb_array":
            return None
        from vservo_gym.envs.rendering import render_frame

        s, points, all_visible = self.sim, self.sim.points, np.ones(self.sim.N, bool)
        return tuple(
            render_frame(s.camera, points[i], s.S[i, :3], s.S[i : i + 1, :2], s.pixels(s.features[i], s.visible[i]),
                         s.visible[i], s.pixels(s.desired[i], all_visible))
            for i in range(self.num_envs)
        )
