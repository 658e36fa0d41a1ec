"""Closed-loop precision study of the reference policies on the native vector env.

:func:`run_precision_batch` is re-exported by :mod:`vservo_gym.policies`;
``benchmarks/analytic_precision.py`` is its command line.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

__all__ = ["run_precision_batch"]


def run_precision_batch(n: int = 100, seed: int = 0, noise_px: float = 0.3, scene: str = "paper",
                        steps: int = 1000, pos_tol: float = 0.01, head_tol_deg: float = 0.5,
                        policy: Any = None, policy_kwargs: Mapping[str, Any] | None = None,
                        **env_kwargs: Any) -> dict[str, np.ndarray]:
    """Closed-loop precision study on the native vector env (``n`` envs, seeds ``seed + i``).

    Runs ``steps`` steps with ``terminate_on_success=False`` (the full episode) and the
    NEXT_STEP episode-start convention (see :class:`AnalyticPolicy`).  Returns arrays of
    length ``n``: ``position_error`` (m) and ``heading_error`` (rad) after the last step,
    ``success`` (both within the tolerances), ``converged_time`` (s, the first time after
    which the true pose stays within the tolerances to the end; NaN if never) and
    ``stop_time`` (s, when the policy's latched stop first fired; NaN if never).
    ``benchmarks/analytic_precision.py`` is its command line.
    """
    import gymnasium as gym

    import vservo_gym  # noqa: F401  (registers the envs)

    env = gym.make_vec("vservo/Parking-v0", num_envs=n, vectorization_mode="vector_entry_point",
                       scene=scene, noise_px=noise_px, terminate_on_success=False,
                       max_episode_steps=steps, **env_kwargs)
    from vservo_gym.policies import AnalyticPolicy

    pol = policy if policy is not None else AnalyticPolicy(action_space=env.single_action_space,
                                                           dt=float(getattr(env.unwrapped, "dt", 0.1)),
                                                           **dict(policy_kwargs or {}))
    obs, _ = env.reset(seed=seed)
    start, pending = np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
    inside_since = np.full(n, np.nan)
    stop_time = np.full(n, np.nan)
    head_tol = np.deg2rad(head_tol_deg)
    pos = head = None
    for k in range(steps):
        a, _ = pol.predict(obs, episode_start=start)
        obs, _, term, trunc, info = env.step(a)
        # NEXT_STEP: obs returned with done is the old episode's last; the *next* step's obs
        # is the new episode's first, so the done flags start the call after the next one
        start, pending = pending, term | trunc
        pos, head = np.asarray(info["position_error"], float), np.asarray(info["heading_error"], float)
        inside = (pos <= pos_tol) & (np.abs(head) <= head_tol)
        inside_since = np.where(inside, np.where(np.isnan(inside_since), (k + 1) * pol.dt, inside_since), np.nan)
        stopped = getattr(pol, "stopped", None)
        if stopped is not None:
            stop_time = np.where(np.isnan(stop_time) & np.asarray(stopped), (k + 1) * pol.dt, stop_time)
    env.close()
    return {"position_error": pos, "heading_error": head,
            "success": (pos <= pos_tol) & (np.abs(head) <= head_tol),
            "converged_time": inside_since, "stop_time": stop_time}
