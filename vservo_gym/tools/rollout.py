"""The one rollout loop: a policy stepping the native vector env, with small recorders.

:func:`run` owns what every episode loop of the project needs and got wrong when each
had its own copy: seeding (env ``i`` of a wave is reset with its own seed), the
``episode_start`` flags that stateful policies need under both autoreset modes, the time
limit, finite-action checks, and which env-steps belong to the episode being measured.
What is measured is left to recorders (as SB3's ``evaluate_policy`` leaves it to
callbacks, and Corke's ``VisualServo.run`` to its ``history``):

* :class:`EpisodeMetrics` -- per-episode success, time to success, final errors, path
  length, control effort, low-visibility fraction (:func:`vservo_gym.tools.evaluation.evaluate`);
* :class:`SettledPrecision` -- errors after a fixed horizon, the time from which the pose
  stays within tolerances, the policy's latched stop time (the precision study);
* :class:`Trace` -- full per-step arrays of chosen envs (figures, imitation data).

``episode_start`` (SB3's convention: True for the call whose observation is the first of
an episode).  With ``SAME_STEP`` autoreset the observation returned with ``done`` is
already the next episode's first, so the next call starts; with Gymnasium's default
``NEXT_STEP`` the observation returned with ``done`` is the old episode's last, the next
step resets (its action is ignored), and the call after *that* starts.

Example::

    >>> import gymnasium as gym, vservo_gym
    >>> from vservo_gym.policies import AnalyticPolicy
    >>> from vservo_gym.tools.rollout import EpisodeMetrics, run
    >>> envs = gym.make_vec("vservo/Parking-v1", num_envs=4, scene="paper").unwrapped
    >>> metrics = EpisodeMetrics()
    >>> run(AnalyticPolicy(dt=envs.config.dt, action_space=envs.single_action_space), envs, [0, 1, 2, 3], [metrics])
    >>> [r["success"] for r in metrics.records]
    [True, True, True, True]
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from gymnasium.vector import AutoresetMode

__all__ = ["run", "EpisodeStarts", "Recorder", "EpisodeMetrics", "SettledPrecision", "Trace", "LOW_VISIBILITY"]

LOW_VISIBILITY = 3  #: fewer features visible than this counts as a low-visibility step


class EpisodeStarts:
    """The ``episode_start`` flags of each ``predict`` call for a vector env's autoreset mode.

    :param num_envs: envs in the batch.
    :param same_step: True for ``AutoresetMode.SAME_STEP`` (SB3's VecEnvs), False for
        Gymnasium's ``NEXT_STEP``.
    """

    def __init__(self, num_envs: int, same_step: bool) -> None:
        self.same_step = same_step
        self.flags = np.ones(num_envs, dtype=bool)  # the first call after reset starts every env
        self._pending = np.zeros(num_envs, dtype=bool)

    def after_step(self, done: np.ndarray) -> np.ndarray:
        """Update with the ``terminated | truncated`` of a step; returns the next call's flags."""
        if self.same_step:
            self.flags = np.asarray(done, dtype=bool).copy()
        else:
            self.flags, self._pending = self._pending, np.asarray(done, dtype=bool).copy()
        return self.flags


class Recorder:
    """What a rollout records; every hook is optional.

    ``on_reset(envs, obs, info)`` once; ``on_step(envs, obs, action, reward, terminated,
    truncated, info, live)`` after every step, ``live`` marking the envs still in their
    first episode *before* this step's end (their step belongs to the measured episode);
    ``on_end(envs, i, info)`` when env ``i``'s measured episode ends."""

    def on_reset(self, envs: Any, obs: dict, info: dict) -> None:
        pass

    def on_step(self, envs: Any, obs: dict, action: np.ndarray, reward: np.ndarray, terminated: np.ndarray,
                truncated: np.ndarray, info: dict, live: np.ndarray) -> None:
        pass

    def on_end(self, envs: Any, i: int, info: dict) -> None:
        pass


def run(policy: Any, envs: Any, seeds: Sequence[int], recorders: Sequence[Recorder] = (), steps: int | None = None,
        deterministic: bool = True, on_episode: Any = None) -> None:
    """Roll ``policy`` out on the native vector env ``envs``, env ``i`` reset with ``seeds[i]``.

    :param policy: an object with SB3's ``predict(obs, state, episode_start, deterministic)``
        on batched dict observations (``reset()`` is called first if it has one).
    :param envs: a :class:`~vservo_gym.envs.vector.ParkingVectorEnv` with ``len(seeds)`` envs.
    :param seeds: one seed per env.
    :param recorders: :class:`Recorder` objects.
    :param steps: run exactly this many steps (episodes restart by autoreset); ``None``: run
        until every env's first episode has ended (the env's time limit bounds it).
    :param deterministic: passed to ``predict``.
    :param on_episode: called with no argument each time a measured episode ends (progress bars).
    :raises ValueError: wrong number of seeds, or a policy returning a non-finite action.
    """
    n = envs.num_envs
    if len(seeds) != n:
        raise ValueError(f"need one seed per env ({n}), got {len(seeds)}")
    if steps is None and envs.max_episode_steps is None:
        raise ValueError("an env without a time limit needs steps=")
    obs, info = envs.reset(seed=[int(s) for s in seeds])
    if hasattr(policy, "reset"):
        policy.reset()
    for r in recorders:
        r.on_reset(envs, obs, info)
    starts = EpisodeStarts(n, envs.metadata.get("autoreset_mode") == AutoresetMode.SAME_STEP)
    live = np.ones(n, dtype=bool)
    k = 0
    while (k < steps) if steps is not None else live.any():
        action, _ = policy.predict(obs, episode_start=starts.flags, deterministic=deterministic)
        action = np.asarray(action, dtype=np.float32).reshape(n, 2)
        if not np.isfinite(action).all():
            raise ValueError(f"policy {type(policy).__name__} returned a non-finite action")
        obs, reward, term, trunc, info = envs.step(action)
        for r in recorders:
            r.on_step(envs, obs, action, reward, term, trunc, info, live)
        ended = live & (term | trunc)
        for i in np.flatnonzero(ended):
            for r in recorders:
                r.on_end(envs, int(i), info)
            if on_episode is not None:
                on_episode()
        live &= ~ended
        starts.after_step(term | trunc)
        k += 1


class EpisodeMetrics(Recorder):
    """Per-episode metrics of the measured episodes (one dict per episode in ``records``,
    in the order they end): ``env``, ``success`` (``is_success`` at the end), ``reached`` (the
    tolerance was entered at some step), ``parked`` (parked at the end), ``time_to_success``
    (s, the first step with ``is_success``, NaN if never), ``time_to_reach`` and
    ``time_to_park`` (s, the env's; inf if never), ``park_time_bound`` (s, the lower bound of
    :func:`vservo_gym.sim.kinematics.park_time_bound` from the start pose), ``final_position_error`` (m),
    ``final_heading_error`` (rad), ``steps``, ``failure`` (``none``, ``features_lost``,
    ``collision``), ``truncated``, ``path_length`` (m), ``control_effort``
    (``sum((v/v_max)^2 + (w/w_max)^2) dt``, s) and ``low_visibility_fraction``."""

    def __init__(self) -> None:
        self.records: list[dict[str, Any]] = []

    def on_reset(self, envs, obs, info) -> None:
        from vservo_gym.sim.kinematics import park_time_bound

        n, cfg = envs.num_envs, envs.config
        self.steps, self.path, self.effort, self.lowvis = np.zeros(n, int), np.zeros(n), np.zeros(n), np.zeros(n, int)
        self.tts = np.full(n, np.nan)
        self.xy = np.asarray(info["pose"], dtype=float)[:, :2].copy()
        self.dt = float(cfg.dt)
        self.bound = park_time_bound(np.asarray(info["pose"], dtype=float), cfg.limits, cfg.dt, cfg.position_tol, cfg.heading_tol,
                                     cfg.stop_speed, cfg.stop_yaw_rate, cfg.park_steps, cfg.camera_offset)

    def on_step(self, envs, obs, action, reward, terminated, truncated, info, live) -> None:
        xy = np.asarray(info["pose"], dtype=float)[:, :2]
        a = live
        self.steps[a] += 1
        self.path[a] += np.hypot(*(xy - self.xy)[a].T)
        self.effort[a] += np.asarray(info["effort"])[a] * self.dt
        self.lowvis[a] += np.asarray(info["n_visible"])[a] < LOW_VISIBILITY
        newly = a & np.asarray(info["is_success"], dtype=bool) & np.isnan(self.tts)
        self.tts[newly] = np.asarray(info["time"], dtype=float)[newly]
        self.xy = xy.copy()
        self._trunc = np.asarray(truncated, dtype=bool)

    def on_end(self, envs, i, info) -> None:
        self.records.append({
            "env": i,
            "success": bool(info["is_success"][i]),
            "reached": bool(info["reached"][i]),
            "parked": bool(info["parked"][i]),
            "time_to_success": float(self.tts[i]),
            "time_to_reach": float(info["time_to_reach"][i]),
            "time_to_park": float(info["time_to_park"][i]),
            "park_time_bound": float(self.bound[i]),
            "final_position_error": float(info["position_error"][i]),
            "final_heading_error": float(info["heading_error"][i]),
            "steps": int(self.steps[i]),
            "failure": str(info["failure"][i]),
            "truncated": bool(self._trunc[i]),
            "path_length": float(self.path[i]),
            "control_effort": float(self.effort[i]),
            "low_visibility_fraction": float(self.lowvis[i] / max(self.steps[i], 1)),
        })


class SettledPrecision(Recorder):
    """Errors after a fixed horizon (use with ``steps=`` and ``terminate_on_success=False``):
    ``position_error`` (m), ``heading_error`` (rad) at the last step, ``converged_time`` (s,
    the first time after which the pose stays within ``pos_tol``/``head_tol`` to the end,
    NaN if never) and ``stop_time`` (s, when the policy's latched ``stopped`` first fired).

    :param pos_tol: position tolerance (m).
    :param head_tol: heading tolerance (rad).
    :param policy: read for its ``stopped`` flags (optional).
    """

    def __init__(self, pos_tol: float, head_tol: float, policy: Any = None) -> None:
        self.pos_tol, self.head_tol, self.policy = pos_tol, head_tol, policy

    def on_reset(self, envs, obs, info) -> None:
        n = envs.num_envs
        self.inside_since, self.stop_time = np.full(n, np.nan), np.full(n, np.nan)
        self.position_error = self.heading_error = None

    def on_step(self, envs, obs, action, reward, terminated, truncated, info, live) -> None:
        pos, head = np.asarray(info["position_error"], float), np.asarray(info["heading_error"], float)
        t = np.asarray(info["time"], float)
        inside = (pos <= self.pos_tol) & (np.abs(head) <= self.head_tol)
        self.inside_since = np.where(inside, np.where(np.isnan(self.inside_since), t, self.inside_since), np.nan)
        stopped = getattr(self.policy, "stopped", None)
        if stopped is not None:
            self.stop_time = np.where(np.isnan(self.stop_time) & np.asarray(stopped), t, self.stop_time)
        self.position_error, self.heading_error = pos, head

    def result(self) -> dict[str, np.ndarray]:
        pos, head = self.position_error, self.heading_error
        return {"position_error": pos, "heading_error": head,
                "success": (pos <= self.pos_tol) & (np.abs(head) <= self.head_tol),
                "converged_time": self.inside_since, "stop_time": self.stop_time}


class Trace(Recorder):
    """Full per-step arrays: ``obs`` (dict of stacked observations, the one each action
    was chosen on), ``action``, ``reward``, ``done``, ``pose`` and ``command``
    for every step of every env (``(T, B, ...)`` by :meth:`arrays`)."""

    def __init__(self) -> None:
        self.rows: dict[str, list] = {k: [] for k in ("obs", "action", "reward", "done", "pose", "command")}

    def on_reset(self, envs, obs, info) -> None:
        self._obs = obs

    def on_step(self, envs, obs, action, reward, terminated, truncated, info, live) -> None:
        r = self.rows
        r["obs"].append(self._obs)
        r["action"].append(np.array(action))
        r["reward"].append(np.asarray(reward, float).copy())
        r["done"].append(np.asarray(terminated) | np.asarray(truncated))
        r["pose"].append(np.asarray(info["pose"], float).copy())
        r["command"].append(np.asarray(info["command"], float).copy())
        self._obs = obs

    def arrays(self) -> dict[str, Any]:
        out = {k: np.array(v) for k, v in self.rows.items() if k != "obs"}
        keys = self.rows["obs"][0].keys() if self.rows["obs"] else ()
        out["obs"] = {k: np.array([o[k] for o in self.rows["obs"]]) for k in keys}
        return out
