"""Reference policies with Stable-Baselines3's ``predict(obs, state, episode_start,
deterministic)`` signature, on the env's dict observations (single or batched).

* :class:`AnalyticPolicy` (:mod:`~vservo_gym.policies.analytic`) -- the paper's motion
  estimator and time-varying controller;
* :class:`OraclePolicy`, :class:`PolarPBVSPolicy` (:mod:`~vservo_gym.policies.pbvs`) -- the
  same controller on the true state, and polar-coordinate PBVS on the estimate;
* :class:`VisibilityPlanner`, :class:`PlannerOracle` (:mod:`~vservo_gym.policies.planner`) --
  the visibility-aware receding-horizon planner on the paper's motion estimate, and on the
  true state;
* :class:`ZeroPolicy`, :class:`RandomPolicy` and the one registry of all of them by name
  (:mod:`~vservo_gym.policies.registry`: :func:`make_policy`, :func:`policy_names`); every
  policy has ``from_env(env, **options)`` (``dt``, action space, robot limits of the env);
* the parts of :class:`AnalyticPolicy`: :class:`MotionFilter`
  (:mod:`~vservo_gym.policies.motion_filter`), :class:`TerminalPhase`
  (:mod:`~vservo_gym.policies.terminal`) and the law :class:`~vservo_gym.control.TimeVaryingLaw`;
* :mod:`~vservo_gym.policies.base` -- shared bookkeeping, the estimator adapter,
  :func:`select_point`, :func:`refine_known_structure`, :class:`EnvParts`.
"""
from vservo_gym.policies.analytic import AnalyticOptions, AnalyticPolicy
from vservo_gym.policies.base import BatchEstimate, EnvParts, env_parts, refine_known_structure, select_point
from vservo_gym.policies.motion_filter import MotionFilter
from vservo_gym.policies.pbvs import OraclePolicy, PolarPBVSPolicy, polar_command
from vservo_gym.policies.planner import PlannerOptions, PlannerOracle, VisibilityPlanner
from vservo_gym.policies.registry import RandomPolicy, ZeroPolicy, make as make_policy, names as policy_names, register as register_policy
from vservo_gym.policies.terminal import Approach, Motion, TerminalPhase

__all__ = ["AnalyticPolicy", "AnalyticOptions", "OraclePolicy", "PolarPBVSPolicy", "BatchEstimate", "select_point",
           "refine_known_structure", "polar_command", "VisibilityPlanner", "PlannerOracle", "PlannerOptions",
           "EnvParts", "env_parts", "MotionFilter", "TerminalPhase", "Approach", "Motion", "ZeroPolicy", "RandomPolicy",
           "make_policy", "policy_names", "register_policy"]
