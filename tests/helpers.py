"""Shared test helpers: one rollout helper, one scene sampler (issue 18, item 9).

* :func:`rollout` drives a single or a vector env with a policy, a callable, a fixed
  action or an action sequence, for ``steps`` steps or to the end of the episode, and
  returns the stacked record (:class:`Rollout`).  A policy on the native vector env goes
  through the project's own loop, :func:`vservo_gym.tools.rollout.run`; everything else
  through the one loop below, so a test asserts on arrays instead of writing a loop.
* :data:`VALID_ENV_KWARGS` (a hypothesis strategy) and :func:`sample_env_kwargs` (numpy)
  draw valid env keywords on the documented ranges, for property tests.

The config fixture (``config``) and the JIT warm-up live in ``conftest.py``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Rollout", "rollout", "autoresetting", "VALID_ENV_KWARGS", "VALID_SCENES", "sample_env_kwargs"]


def _copy(x: Any) -> Any:
    """A snapshot of an observation or info (envs may reuse their buffers)."""
    if isinstance(x, dict):
        return {k: _copy(v) for k, v in x.items()}
    return np.array(x) if isinstance(x, np.ndarray) else x


@dataclass
class Rollout:
    """What a rollout saw, stacked on a leading time axis.

    ``obs[0]`` is the observation the first action was chosen on, ``obs[k + 1]`` the one step
    ``k`` returned (``T + 1`` entries; with ``restart=True`` the reset observations after an
    episode's end are not recorded); ``actions``, ``rewards``, ``terminated``, ``truncated``
    and ``infos`` have one entry per step (``T``)."""

    obs: Any
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    infos: list[dict] = field(default_factory=list)
    reset_info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def done(self) -> np.ndarray:
        return self.terminated | self.truncated

    @property
    def info(self) -> dict:
        """The last step's info."""
        return self.infos[-1]

    def stacked(self, key: str) -> np.ndarray:
        """``infos[k][key]`` for every step, as one array."""
        return np.array([i[key] for i in self.infos])


def _stack(items: list) -> Any:
    if items and isinstance(items[0], dict):
        return {k: np.array([o[k] for o in items]) for k in items[0]}
    return np.array(items)


class _Collect:
    """A :class:`vservo_gym.tools.rollout.Recorder` that keeps every step (duck-typed: the
    recorder hooks are all :func:`run` calls)."""

    def __init__(self) -> None:
        self.obs: list = []
        self.rows: list[tuple] = []
        self.reset_info: dict = {}

    def on_reset(self, envs, obs, info) -> None:
        self.obs.append(_copy(obs))
        self.reset_info = _copy(info)

    def on_step(self, envs, obs, action, reward, terminated, truncated, info, live) -> None:
        self.obs.append(_copy(obs))
        self.rows.append((np.array(action), np.array(reward), np.array(terminated), np.array(truncated), _copy(info)))

    def on_end(self, envs, i, info) -> None:
        pass

    def result(self) -> Rollout:
        a, r, te, tr, infos = zip(*self.rows) if self.rows else ((),) * 5
        obs = self.obs if self.obs[0] is not None else self.obs[1:]  # not reset: no first observation
        return Rollout(_stack(obs), np.array(a), np.array(r), np.array(te, bool), np.array(tr, bool), list(infos),
                       self.reset_info)


def _native_vector(env: Any) -> bool:
    from vservo_gym.envs.vector import ParkingVectorEnv

    return isinstance(env, ParkingVectorEnv)


def rollout(env: Any, *, policy: Any = None, action: Any = None, actions: Any = None, steps: int | None = None,
            seed: int | list[int] | None = None, options: dict | None = None, reset: bool = True,
            until_done: bool = False, restart: bool = False) -> Rollout:
    """Step ``env`` (single or vector) and return everything it returned.

    Exactly one of:

    :param policy: an object with SB3's ``predict`` (``reset()`` is called after the env's
        reset; a vector env's ``episode_start`` flags follow its autoreset mode), or a
        callable ``f(obs) -> action``.
    :param action: one action, repeated (on a vector env a single env's action is given to
        every env).
    :param actions: a sequence of actions, one per step (same broadcasting as ``action``).

    :param steps: at most this many steps (default: ``len(actions)``; required otherwise
        unless ``until_done``).
    :param seed: the reset seed (a vector env also takes one seed per env).
    :param options: the reset options.
    :param reset: reset first (False: continue from the env's current state; ``obs`` then
        holds only the ``T`` observations the steps returned).
    :param until_done: stop after the step that ends the episode (a vector env: once every
        env's first episode has ended).
    :param restart: a single env is reset after an episode ends (and the rollout goes on).
    """
    if sum(x is not None for x in (policy, action, actions)) != 1:
        raise ValueError("give exactly one of policy=, action=, actions=")
    if actions is not None:
        actions = np.asarray(actions)
        steps = len(actions) if steps is None else min(steps, len(actions))
    if steps is None and not until_done:
        raise ValueError("give steps= or until_done=True")
    vector = hasattr(env, "num_envs")
    predicts = policy is not None and hasattr(policy, "predict")
    # run() does either a fixed number of steps or every env's first episode (under the env's time limit)
    fits_run = (steps is None and getattr(env, "max_episode_steps", None)) if until_done else steps is not None
    if vector and predicts and reset and options is None and _native_vector(env) and fits_run:
        from vservo_gym.tools.rollout import run

        n = env.num_envs
        seeds = list(seed) if isinstance(seed, (list, tuple, np.ndarray)) else [(0 if seed is None else seed) + i for i in range(n)]
        rec = _Collect()
        run(policy, env, seeds, [rec], steps=None if until_done else steps)
        return rec.result()
    return _loop(env, policy, predicts, action, actions, steps, seed, options, reset, until_done, restart, vector)


def _loop(env, policy, predicts, action, actions, steps, seed, options, reset, until_done, restart, vector) -> Rollout:
    from gymnasium.vector import AutoresetMode

    from vservo_gym.tools.rollout import EpisodeStarts

    obs, reset_info = env.reset(seed=seed, options=options) if reset else (None, {})
    if predicts and reset and hasattr(policy, "reset"):
        policy.reset()
    n = env.num_envs if vector else 1
    starts = EpisodeStarts(n, env.metadata.get("autoreset_mode") == AutoresetMode.SAME_STEP) if vector else None
    ended = np.zeros(n, dtype=bool)
    rec = _Collect()
    rec.on_reset(env, obs, reset_info)
    k = 0
    while steps is None or k < steps:
        a = _choose(env, obs, k, policy, predicts, action, actions, vector, starts)
        obs, reward, term, trunc, info = env.step(a)
        rec.on_step(env, obs, a, reward, term, trunc, info, None)
        done = np.asarray(term | trunc if vector else (term or trunc), dtype=bool).reshape(n)
        ended |= done
        if starts is not None:
            starts.after_step(done)
        k += 1
        if until_done and ended.all():
            break
        if restart and not vector and done.all():
            obs, _ = env.reset()
    return rec.result()


def _choose(env, obs, k, policy, predicts, action, actions, vector, starts) -> np.ndarray:
    if predicts:
        a = policy.predict(obs, episode_start=starts.flags)[0] if vector else policy.predict(obs)[0]
    elif policy is not None:
        a = policy(obs)
    else:
        a = np.asarray(action if actions is None else actions[k])
    if vector and np.shape(a) == env.single_action_space.shape:
        a = np.repeat(np.asarray(a)[None], env.num_envs, 0)
    return a


# ---------------------------------------------------------------- scene sampler
VALID_SCENES = ("paper", "experiment", "floor", "random", "vertical_line")


def _strategy():
    """Valid env keywords on the documented ranges (ParkingConfig's docstring), written
    out here so that a change of the code's table shows up in the property tests."""
    from hypothesis import strategies as st

    return st.fixed_dictionaries(
        {"scene": st.sampled_from(VALID_SCENES),
         "n_features": st.integers(2, 6), "noise_px": st.floats(0, 100), "dropout": st.floats(0, 1),
         "latency_steps": st.integers(0, 1), "dt": st.floats(1e-3, 1), "camera_offset": st.floats(-1, 1),
         "position_tol": st.floats(1e-3, 10), "heading_tol": st.floats(1e-3, math.pi), "min_distance": st.floats(0, 10),
         "terminate_on_success": st.booleans(), "reward_mode": st.sampled_from(["dense", "sparse"]),
         "heading_weight": st.floats(0, 1e6), "effort_weight": st.floats(0, 1e6), "visibility_weight": st.floats(0, 1e6),
         "success_bonus": st.floats(0, 1e6), "failure_penalty": st.floats(0, 1e6), "lost_steps": st.integers(1, 20),
         "v_max": st.floats(1e-3, 10), "w_max": st.floats(1e-3, 20), "a_v_max": st.one_of(st.floats(1e-3, 1e3), st.just(math.inf)),
         "a_w_max": st.one_of(st.floats(1e-3, 1e3), st.just(math.inf))})


VALID_ENV_KWARGS = _strategy()  #: hypothesis strategy of valid env keywords


def sample_env_kwargs(n: int, seed: int = 0, scenes: tuple[str, ...] = VALID_SCENES) -> list[tuple[dict, int]]:
    """``n`` draws of (valid env keywords, reset seed) without hypothesis: a scene (a feature
    count for ``random``), noise, latency and dropout on their documented ranges (moderate values, so that episodes
    are not all lost at once), for tests that loop over random valid scenes."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        kw = {"scene": str(rng.choice(scenes)), "noise_px": float(rng.uniform(0, 1)), "dropout": float(rng.uniform(0, 0.3)),
              "latency_steps": int(rng.integers(0, 2))}
        if kw["scene"] == "random":  # the named scenes have their own points
            kw["n_features"] = int(rng.integers(2, 7))
        out.append((kw, int(rng.integers(0, 2**31))))
    return out



def autoresetting(env: Any) -> Any:
    """``env`` as a one-env Gymnasium ``SyncVectorEnv`` (next-step autoreset): the reference a
    native vector env's row is compared with, step by step through episode ends."""
    import gymnasium as gym

    return gym.vector.SyncVectorEnv([lambda: env], autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP)
