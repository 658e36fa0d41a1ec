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

    Runs ``steps`` steps with ``terminate_on_success=False`` (the full episode) by
    :func:`vservo_gym.tools.rollout.run` with :class:`~vservo_gym.tools.rollout.SettledPrecision`.  Returns arrays of
    length ``n``: ``position_error`` (m) and ``heading_error`` (rad) after the last step,
    ``success`` (both within the tolerances), ``converged_time`` (s, the first time after
    which the true pose stays within the tolerances to the end; NaN if never) and
    ``stop_time`` (s, when the policy's latched stop first fired; NaN if never).
    ``benchmarks/analytic_precision.py`` is its command line.
    """
    import gymnasium as gym

    import vservo_gym  # noqa: F401  (registers the envs)

    from vservo_gym.tools import rollout

    env = gym.make_vec("vservo/Parking-v1", num_envs=n, vectorization_mode="vector_entry_point",
                       scene=scene, noise_px=noise_px, terminate_on_success=False,
                       max_episode_steps=steps, **env_kwargs).unwrapped
    from vservo_gym.policies import AnalyticPolicy

    # from_env: the env's dt, action space and acceleration limits (env_kwargs may set limits)
    pol = policy if policy is not None else AnalyticPolicy.from_env(env, **dict(policy_kwargs or {}))
    rec = rollout.SettledPrecision(pos_tol, np.deg2rad(head_tol_deg), pol)
    rollout.run(pol, env, [seed + i for i in range(n)], [rec], steps=steps)
    env.close()
    return rec.result()
