"""Reference policies with Stable-Baselines3's ``predict(obs, state, episode_start,
deterministic)`` signature, on the env's dict observations (single or batched).

* :class:`AnalyticPolicy` (:mod:`~vservo_gym.policies.analytic`) -- the paper's motion
  estimator and time-varying controller;
* :class:`OraclePolicy`, :class:`PolarPBVSPolicy` (:mod:`~vservo_gym.policies.pbvs`) -- the
  same controller on the true state, and polar-coordinate PBVS on the estimate;
* :class:`VisibilityPlanner`, :class:`PlannerOracle` (:mod:`~vservo_gym.policies.planner`) --
  the visibility-aware receding-horizon planner on the paper's motion estimate, and on the
  true state;
* :mod:`~vservo_gym.policies.base` -- shared bookkeeping, the estimator adapter,
  :func:`select_point`, :func:`refine_known_structure`.
"""
from vservo_gym.policies.analytic import AnalyticOptions, AnalyticPolicy
from vservo_gym.policies.base import BatchEstimate, refine_known_structure, select_point
from vservo_gym.policies.pbvs import OraclePolicy, PolarPBVSPolicy, polar_command
from vservo_gym.policies.planner import PlannerOptions, PlannerOracle, VisibilityPlanner

__all__ = ["AnalyticPolicy", "AnalyticOptions", "OraclePolicy", "PolarPBVSPolicy", "BatchEstimate", "select_point",
           "refine_known_structure", "polar_command", "VisibilityPlanner", "PlannerOracle", "PlannerOptions"]
