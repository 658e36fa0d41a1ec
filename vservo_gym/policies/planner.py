"""Visibility-aware receding-horizon planner: :class:`VisibilityPlanner` (image-based, on the
paper's motion estimate) and :class:`PlannerOracle` (the same planner on the true state).

Why: the paper's law (49)-(57) has no visibility constraint; every failure of the analytic
and oracle policies on the benchmark is ``features_lost``.  Of the approaches in the
literature (optimal FOV-constrained paths: Bhattacharya, Murrieta-Cid, Hutchinson, T-RO 2007;
Salaris et al., T-RO 2010; switching epipolar schemes: Lopez-Nicolas et al., Xu et al. 2014)
the optimal-path families are derived for one feature and a symmetric FOV, and the switching
schemes for a fixed sequence of motions; a receding-horizon search over ``(v, w)`` that
predicts visibility from the estimated structure handles any number of points, an
asymmetric image, occlusion-free random scenes and the robot's acceleration limits, at a
cost that a compiled rollout makes small.

The method, each control period (:func:`plan_batch`, one compiled kernel for all envs):

1. **State**: the camera pose ``(x, y, h)`` in the goal frame ``F*`` and the points ``P_j``.
   :class:`VisibilityPlanner` takes them from the paper's motion estimate, filtered by the
   :class:`~vservo_gym.policies.motion_filter.MotionFilter` of
   :class:`~vservo_gym.policies.AnalyticPolicy` (its mechanisms 2-3): ``h = -theta``,
   ``p = -R(h) T`` (:func:`~vservo_gym.vision.estimation.pose_from_motion`) with ``T = t /
   s``, ``s = 1/X_i*`` the online scale of point ``i`` (least squares of the image motion on
   the commanded ``v``, with a prior ``depth_prior`` that only matters before the robot has
   moved), and ``P_j = (X_j*/X_i*) / s * (1, y_j*, z_j*)`` from the desired image and the
   averaged depth ratios (Eqs. (11)-(14)).  Nothing privileged is used.
2. **Candidates**: a first segment of one of the durations ``segments_s`` at a constant command
   from the grid ``v_levels x w_levels`` (times the speed limits), or the tail law itself, followed by the
   **tail law** up to ``horizon_s``: the polar-coordinate law of Aicardi et al. (1995), in
   its forward form or its backward form (the law on the pose rotated by pi: ``(v, w) ->
   (-v', w')`` of the law at ``(-x, -y, h)``), both globally convergent to the goal pose.
   The rollout applies the robot's speed and acceleration limits (the env's exact arc).
3. **Cost** of a rollout: ``sum dt (|p| + heading_weight |h|)`` plus ``final_weight`` times the
   final value, plus ``visibility_weight`` per second and missing point below ``need_visible``
   points (or below what the goal itself shows) predicted inside the image shrunk by
   ``fov_shrink``, ``lost_weight`` per second with fewer than 2 for longer than
   ``lost_grace_s`` in a row (the env's ``features_lost`` comes after 1 s), and
   ``collision_weight`` per second nearer than ``collision_distance`` to a point.
4. **Commitment**: the plan chosen last (the rest of its segment, then its tail law) is
   re-costed each period and kept unless another is cheaper by ``switch_cost`` (near-ties
   otherwise make the first command chatter between forward and backward).
5. The first command of the cheapest rollout is applied.  Within ``near_radius`` of the goal
   (and ``near_heading``) the search is skipped and the tail law chosen last runs on (all features
   are in view there), with its own gain ``near_gamma``: the exponential approach at
   ``gamma`` would spend seconds on the last centimetres.  Within a **terminal band** (``goal_radius`` for the true state; for
   the estimate, ``band_gain`` times the RMS of its own innovation, clipped to ``band_max``:
   a few mm at 0.3 px, about 1 cm at 2 px) the position is at its noise floor and the robot
   only turns to the goal heading (stopping within ``goal_heading``), until it is twice the
   band away.

Example::

    >>> import gymnasium as gym, vservo_gym
    >>> env = gym.make("vservo/ParkingBenchmark-v1")
    >>> pol = VisibilityPlanner.from_env(env)
    >>> obs, info = env.reset(seed=3)
    >>> for _ in range(300):
    ...     action, _ = pol.predict(obs)
    ...     obs, r, terminated, truncated, info = env.step(action)
    ...     if terminated or truncated:
    ...         break
    >>> bool(info["is_success"])
    True
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Mapping

import numpy as np
from numba import prange

from vservo_gym.core.jit import njit

from vservo_gym.control.law import polar_law
from vservo_gym.core.geometry import in_view_one, to_camera_one, wrap_atan2
from vservo_gym.core import fields as F
from vservo_gym.core.layout import Layout
from vservo_gym.policies.analytic_options import AnalyticOptions
from vservo_gym.policies.base import _ServoBase, env_parts, select_point
from vservo_gym.policies.motion_filter import MotionFilter
from vservo_gym.policies._checks import _checked, _got, _real, _unknown
from vservo_gym.sim.kinematics import RobotLimits, arc_step, clip_command
from vservo_gym.vision.camera import CameraIntrinsics
from vservo_gym.vision.checks import instance

__all__ = ["PlannerOptions", "VisibilityPlanner", "PlannerOracle", "plan_batch", "image_box", "OPT", "MEMORY", "LIMITS"]

#: the kernel's settings vector: the scalar fields of :class:`PlannerOptions`, by name
OPT = Layout("horizon_s", "step_s", "gamma", "k", "h_gain", "heading_weight", "final_weight", "need_visible",
             "visibility_weight", "lost_weight", "collision_distance", "collision_weight", "switch_cost", "goal_radius",
             "goal_heading", "near_radius", "lost_grace_s", "near_gamma", "near_heading")
#: a plan_batch memory row: the tail law followed (0 forward, 1 backward, -1 none), the candidate followed
#: (K = the tail law alone, -1 none), the time since it was chosen (s), 1.0 while settled in the terminal band
MEMORY = Layout("law", "candidate", "elapsed", "settled")
#: the limits the rollouts apply: speeds (m/s, rad/s) and accelerations (m/s^2, rad/s^2)
LIMITS = Layout("v_max", "w_max", "a_v_max", "a_w_max")
O, M, L = OPT.at, MEMORY.at, LIMITS.at  # numba reads these namedtuples as constants


_TAIL = {"low": 0.0, "high": 100.0, "low_open": True}  # the tail law's gains
_COST = {"low": 0.0, "high": 1e6}  # cost weights: >= 0 for the rollout's early exit
_LEVELS = {"low": -1.0, "high": 1.0, "sizes": (1, 21), "unit": "fractions of the limits"}


@F.specified()
@dataclasses.dataclass(frozen=True)
class PlannerOptions:
    """Settings of the planner (module docstring, steps 2-4).  Times in s, lengths in m.

    Every field is checked on construction (``TypeError`` for a wrong type, ``ValueError`` out
    of range, naming the field; stored as float, int, tuples of floats), from the field specs;
    the tail law's gains keep its conditions, and the rollout's early exit needs every cost term
    >= 0; ``step_s`` in [horizon_s / 10000, horizon_s] (at most 10000 rollout steps),
    ``segments_s`` in (0, horizon_s] and ``band_max`` in [goal_radius, 1] are checked after:

    {spec_table}
    """

    horizon_s: float = F.real(12.0, 0.0, 600.0, low_open=True, unit="s")
    segments_s: tuple[float, ...] = F.reals((1.0, 3.0), 0.0, 600.0, (1, 8), low_open=True, unit="s",
                                            doc="durations of the constant first segment")
    step_s: float = F.real(0.2, 0.0, 10.0, low_open=True, unit="s",
                           doc="rollout time step (the commands are recomputed every control period)")
    v_levels: tuple[float, ...] = F.reals((-1.0, -0.5, 0.0, 0.5, 1.0), **_LEVELS)
    w_levels: tuple[float, ...] = F.reals((-1.0, -0.5, 0.0, 0.5, 1.0), **_LEVELS)
    gamma: float = F.real(0.5, doc="tail law: v = gamma cos(a) e", **_TAIL)
    near_gamma: float = F.real(2.0, doc="the tail law's gamma within near_radius: the final approach, all points in view, "
                                        "no search", **_TAIL)
    k: float = F.real(1.0, doc="tail law: bearing gain", **_TAIL)
    h_gain: float = F.real(1.5, doc="tail law: approach-direction gain", **_TAIL)
    heading_weight: float = F.real(0.5, **_COST)
    final_weight: float = F.real(5.0, **_COST)
    need_visible: int = F.integer(3, 0, 64, unit="points")
    visibility_weight: float = F.real(2.0, **_COST)
    lost_weight: float = F.real(50.0, **_COST)
    lost_grace_s: float = F.real(0.5, 0.0, 600.0, unit="s", doc="fewer than 2 points costs lost_weight only after this "
                                                                "long in a row (the env allows 1 s)")
    fov_shrink: float = F.real(0.9, 0.0, 1.0, low_open=True)
    collision_distance: float = F.real(0.3, 0.0, 10.0, unit="m")
    collision_weight: float = F.real(100.0, **_COST)
    switch_cost: float = F.real(0.3, **_COST)
    goal_radius: float = F.real(0.003, 0.0, 1.0, low_open=True, unit="m")
    near_radius: float = F.real(0.1, 0.0, 10.0, unit="m", doc="within this distance (and near_heading) no search: the tail law chosen last")
    near_heading: float = F.real(0.2, 0.0, math.pi, unit="rad", doc="no search within near_radius and this heading error")
    band_gain: float = F.real(0.5, 0.0, 100.0, doc="terminal band = band_gain x RMS position innovation (image-based planner)")
    band_rate: float = F.real(0.05, 0.0, 1.0, low_open=True, doc="its running-average rate per frame")
    band_max: float = F.real(0.03, 0.0, 1.0, low_open=True, unit="m")
    goal_heading: float = F.real(0.003, 0.0, math.pi, low_open=True, unit="rad")
    depth_prior: float = F.real(2.5, 0.0, 1e3, low_open=True, unit="m", doc="prior depth X_i* until the online scale is known")
    prior_weight: float = F.real(0.02, 0.0, 1e3, low_open=True, unit="m^2", doc="weight of the prior, in m^2 of commanded motion")

    def __post_init__(self) -> None:
        F.validate(self)
        if not self.horizon_s / 10_000 <= self.step_s <= self.horizon_s:
            raise ValueError(f"step_s must be in [horizon_s / 10000, horizon_s] = [{self.horizon_s / 10_000:g}, {self.horizon_s:g}] s, "
                             f"got {self.step_s!r}")
        if max(self.segments_s) > self.horizon_s:
            raise ValueError(f"segments_s must be durations in (0, horizon_s = {self.horizon_s:g}] s, got {self.segments_s!r}")
        if self.band_max < self.goal_radius:
            raise ValueError(f"band_max must be in [goal_radius, 1] = [{self.goal_radius:g}, 1] m, got {self.band_max!r}")

    def pack(self) -> np.ndarray:
        """The scalar settings as the kernel's float64 vector (layout :data:`OPT`)."""
        return OPT.pack(**{name: getattr(self, name) for name in OPT.names})

    def grid(self) -> np.ndarray:
        """``(K, 3)`` first segments: commands as fractions of ``(v_max, w_max)`` and durations (s)."""
        return np.array([(v, w, d) for d in self.segments_s for v in self.v_levels for w in self.w_levels], dtype=np.float64)


def image_box(camera: Any, shrink: float = 1.0) -> np.ndarray:
    """``(y_lo, y_hi, z_lo, z_hi)``: the normalized coordinates of the usable image (inside
    ``margin_px``, :meth:`~vservo_gym.vision.camera.CameraIntrinsics.image_box`), shrunk about its centre by ``shrink``."""
    y_lo, y_hi, z_lo, z_hi = camera.image_box().tolist()
    yc, zc = 0.5 * (y_hi + y_lo), 0.5 * (z_hi + z_lo)
    return np.array([yc + shrink * (y_lo - yc), yc + shrink * (y_hi - yc), zc + shrink * (z_lo - zc), zc + shrink * (z_hi - zc)])


# --------------------------------------------------------------------------- compiled kernel
@njit(cache=True)
def _n_visible(x, y, h, P, box, min_depth):
    c, s = math.cos(h), math.sin(h)
    n = 0
    near = 1e9
    for j in range(P.shape[0]):
        near = min(near, math.hypot(P[j, 0] - x, P[j, 1] - y))
        X, Y = to_camera_one(P[j, 0], P[j, 1], x, y, c, s)  # Eqs. (7)-(8)
        if X <= min_depth:
            continue
        # Eq. (4) as Y / X, the planner's rounding (geometry.project_one's Y * (1/X) differs in the last bit)
        if in_view_one(X, Y / X, P[j, 2] / X, min_depth, box[0], box[1], box[2], box[3]):
            n += 1
    return n, near


@njit(cache=True)
def _rollout(x, y, h, v0, w0, cand_v, cand_w, switch, use_law, backward, P, box, min_depth, lim, opt, need, bound):
    """Cost of one candidate (module docstring, step 3) and its first command; stops early
    (returning a cost above ``bound``) once the running cost exceeds ``bound``."""
    horizon, dt = opt[O.horizon_s], opt[O.step_s]
    gamma, k, h_gain, hw, fw = opt[O.gamma], opt[O.k], opt[O.h_gain], opt[O.heading_weight], opt[O.final_weight]
    vis_w, lost_w, col_d, col_w = opt[O.visibility_weight], opt[O.lost_weight], opt[O.collision_distance], opt[O.collision_weight]
    lost = min(2.0, need)
    eps_pos, eps_h = opt[O.goal_radius], opt[O.goal_heading]
    v_max, w_max, dv, dw = lim[L.v_max], lim[L.w_max], lim[L.a_v_max] * dt, lim[L.a_w_max] * dt
    n_steps = int(round(horizon / dt))
    n_first = int(round(switch / dt))
    cost, first_v, first_w, lost_run = 0.0, 0.0, 0.0, 0.0
    v, w = v0, w0
    for n in range(n_steps):
        if n < n_first and not use_law:
            cv, cw = cand_v * v_max, cand_w * w_max
        else:
            cv, cw = polar_law(x, y, h, backward, gamma, k, h_gain, eps_pos, eps_h)
        if n == 0:
            first_v, first_w = cv, cw
        v, w = clip_command(cv, cw, v, w, v_max, w_max, dv, dw)
        x, y, h = arc_step(x, y, h, v, w, dt, 0.0)
        nv, near = _n_visible(x, y, h, P, box, min_depth)
        cost += dt * (math.hypot(x, y) + hw * abs(wrap_atan2(h)))
        if nv < need:
            cost += dt * vis_w * (need - nv)
        lost_run = lost_run + dt if nv < lost else 0.0
        if lost_run > opt[O.lost_grace_s]:
            cost += dt * lost_w
        if near < col_d:
            cost += dt * col_w
        if cost > bound:  # every term is >= 0: this candidate cannot win any more
            return cost, first_v, first_w
    cost += fw * (math.hypot(x, y) + hw * abs(wrap_atan2(h)))
    return cost, first_v, first_w


@njit(cache=True)
def _plan_one(x, y, h, v0, w0, P, box, band, mem, min_depth, lim, opt, grid, dt_ctrl):
    """One env's planning step (see :func:`plan_batch`); returns the command, updates ``mem``."""
    K = grid.shape[0]
    e = math.hypot(x, y)
    mem[M.settled] = 1.0 if (e < band or (mem[M.settled] == 1.0 and e < 2.0 * band)) else 0.0
    if mem[M.settled] == 1.0:  # the position is at its noise floor: align the heading only
        hw = wrap_atan2(h)
        return 0.0, (0.0 if abs(hw) < opt[O.goal_heading] else -opt[O.k] * hw)
    if e < opt[O.near_radius] and abs(wrap_atan2(h)) < opt[O.near_heading]:  # at the goal the image is full: no search
        d = max(int(mem[M.law]), 0)
        mem[M.law], mem[M.candidate], mem[M.elapsed] = d, K, 0.0
        return polar_law(x, y, h, d == 1, opt[O.near_gamma], opt[O.k], opt[O.h_gain], opt[O.goal_radius], opt[O.goal_heading])
    # what the goal itself shows in the shrunk image bounds the requirement (else waiting
    # far away looks cheaper than arriving: the penalty would never end at the goal)
    need = min(opt[O.need_visible], float(_n_visible(0.0, 0.0, 0.0, P, box, min_depth)[0]))
    best, bv, bw, bd, bc = 1e300, 0.0, 0.0, 0, K
    d0, c0 = int(mem[M.law]), int(mem[M.candidate])
    if d0 >= 0 and c0 >= 0:  # the plan being followed: the rest of its segment, then its tail law
        law = c0 == K or mem[M.elapsed] >= grid[c0, 2]
        cv, cw, sw = (0.0, 0.0, 0.0) if law else (grid[c0, 0], grid[c0, 1], grid[c0, 2] - mem[M.elapsed])
        best, bv, bw = _rollout(x, y, h, v0, w0, cv, cw, sw, law, d0 == 1, P, box, min_depth, lim, opt, need, 1e300)
        bd, bc = d0, (K if law else c0)
    # another plan must be better by switch_cost (hysteresis: no chattering between near-ties)
    extra = opt[O.switch_cost] if best < 1e300 else 0.0
    for d in range(2):
        for cc in range(K + 1):
            c = (cc + K) % (K + 1)  # the tail law alone first: it usually wins, a tight bound early
            law = c == K
            cv, cw, sw = (0.0, 0.0, 0.0) if law else (grid[c, 0], grid[c, 1], grid[c, 2])
            cost, fv, fw = _rollout(x, y, h, v0, w0, cv, cw, sw, law, d == 1, P, box, min_depth, lim, opt, need, best - extra)
            if cost + extra < best:
                best, bv, bw, bd, bc = cost + extra, fv, fw, d, c
                mem[M.elapsed] = 0.0
    mem[M.law], mem[M.candidate] = bd, bc
    mem[M.elapsed] += dt_ctrl
    return bv, bw


@njit(cache=True, parallel=True)
def plan_batch(pose, points, u_prev, ok, box, band, memory, min_depth, lim, opt, grid, dt_ctrl, out):
    """The planner for every env ``b``: ``pose`` ``(B, 3)``, ``points`` ``(B, N, 3)`` in ``F*``,
    ``u_prev`` ``(B, 2)`` the applied command, ``ok`` ``(B,)`` whether the state is known (else
    the command is 0), ``box`` ``(B, 4)`` each env's image box (:func:`image_box`), ``band``
    ``(B,)`` the terminal band (m).  ``memory`` ``(B, 4)`` (layout :data:`MEMORY`) is updated in
    place (settled: left beyond twice the band); ``lim`` has the layout :data:`LIMITS`, ``opt``
    :data:`OPT`.  Writes the command ``out`` ``(B, 2)``."""
    for b in prange(pose.shape[0]):
        if not ok[b]:
            out[b, 0], out[b, 1] = 0.0, 0.0
            continue
        out[b, 0], out[b, 1] = _plan_one(pose[b, 0], pose[b, 1], pose[b, 2], u_prev[b, 0], u_prev[b, 1], points[b], box[b],
                                         band[b], memory[b], min_depth, lim, opt, grid, dt_ctrl)


# --------------------------------------------------------------------------- policies
_MEMORY0 = MEMORY.pack(law=-1.0, candidate=-1.0, elapsed=0.0, settled=0.0)  #: no tail law, no candidate, 0 s, not settled


class _PlannerMixin:
    """Shared planning step: limits, the image box, the per-env plan memory and the kernel call."""

    def _alloc(self, B: int, N: int) -> None:
        super()._alloc(B, N)
        self._memory = np.tile(_MEMORY0, (B, 1))

    def _setup_planner(self, camera: Any, min_depth: float, limits: Any, options: PlannerOptions | None) -> None:
        if camera is None:
            raise ValueError("camera must be given (a CameraIntrinsics, or one per env) to predict visibility; use from_env(env)")
        cams = list(camera) if isinstance(camera, (list, tuple)) else [camera]  # one camera, or one per env
        if not cams or not all(isinstance(c, CameraIntrinsics) for c in cams):
            raise TypeError(f"camera must be a CameraIntrinsics or a non-empty list of them (one per env), got {_got(camera)}")
        self.planner_options = instance(options, "options", PlannerOptions, none_ok=True) or PlannerOptions()
        limits = instance(limits, "limits", RobotLimits, none_ok=True) or RobotLimits()
        self.camera, self.min_depth = camera, _real(0.0, 10.0, "(", "metres")(min_depth, "min_depth")
        self.box = np.array([image_box(c, self.planner_options.fov_shrink) for c in cams])
        self.lim = LIMITS.pack(v_max=min(limits.v_max, self.high[0]), w_max=min(limits.w_max, self.high[1]),
                               a_v_max=limits.a_v_max, a_w_max=limits.a_w_max)
        self._opt, self._grid = self.planner_options.pack(), self.planner_options.grid()

    def _plan(self, pose: np.ndarray, points: np.ndarray, u_prev: np.ndarray, ok: np.ndarray,
              band: np.ndarray | None = None) -> np.ndarray:
        B = pose.shape[0]
        self._memory[self._need_plan_start] = _MEMORY0
        band = np.full(B, self.planner_options.goal_radius) if band is None else np.ascontiguousarray(band, dtype=float)
        out = np.zeros((B, 2))
        if len(self.box) not in (1, B):
            raise ValueError(f"the planner has {len(self.box)} cameras for a batch of {B} envs")
        box = np.ascontiguousarray(np.broadcast_to(self.box, (B, 4)))
        plan_batch(np.ascontiguousarray(np.nan_to_num(pose)), np.ascontiguousarray(np.nan_to_num(points)),
                   np.ascontiguousarray(u_prev, dtype=float), np.ascontiguousarray(ok), box, band, self._memory,
                   self.min_depth, self.lim, self._opt, self._grid, self.dt, out)
        return out

    def _limit(self, u: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The command as the robot will apply it (speed and acceleration limits)."""
        u = np.clip(u, self.low, self.high)
        step = self.lim[[L.a_v_max, L.a_w_max]] * self.dt
        return np.clip(u, u_prev - step, u_prev + step)


def _planner_parts(env: Any) -> dict[str, Any]:
    """The constructor arguments a planner reads of ``env`` (:func:`~vservo_gym.policies.base.env_parts`)."""
    parts = env_parts(env)
    return {"dt": parts.dt, "camera": parts.camera, "min_depth": parts.min_depth, "limits": parts.limits,
            "action_space": parts.action_space}


class VisibilityPlanner(_PlannerMixin, _ServoBase):
    """The receding-horizon planner on the paper's motion estimate (image-based; module docstring).

    :param dt: control period (s).
    :param camera: the camera's :class:`~vservo_gym.vision.camera.CameraIntrinsics` (the usable
        image, for the predicted visibility), or a list of one per env.
    :param min_depth: a point nearer than this along the optical axis is not seen, in (0, 10] m.
    :param limits: the robot's :class:`~vservo_gym.sim.kinematics.RobotLimits` (what the rollouts apply), or None (defaults).
    :param options: :class:`PlannerOptions` or None (defaults).  All checked (``TypeError``/``ValueError`` naming the argument).
    :param action_space, v_max, w_max: the action box, as in :class:`~vservo_gym.policies.AnalyticPolicy`.
    :param estimator: the motion estimator, as in :class:`~vservo_gym.policies.AnalyticPolicy`.
    :param analytic: fields of :class:`~vservo_gym.policies.AnalyticOptions` for the estimate's
        :class:`~vservo_gym.policies.motion_filter.MotionFilter` (mechanisms 2-3).
    """

    def __init__(self, dt: float = 0.1, camera: Any = None, min_depth: float = 0.2, limits: Any = None,
                 options: PlannerOptions | None = None, action_space: Any = None, v_max: float | None = None,
                 w_max: float | None = None, estimator: Callable[..., Any] | None = None, **analytic: Any) -> None:
        dt, v_max, w_max, action_space, estimator = _checked(dt=dt, v_max=v_max, w_max=w_max, action_space=action_space,
                                                             estimator=estimator)
        super().__init__(dt, v_max, w_max, action_space)
        _unknown(list(analytic), [f.name for f in dataclasses.fields(AnalyticOptions)], "a VisibilityPlanner argument or AnalyticOptions field")
        self.analytic_options = AnalyticOptions(**analytic)
        self.filter = MotionFilter.from_options(self.dt, self.analytic_options, estimator)
        self._setup_planner(camera, min_depth, limits, options)

    @classmethod
    def from_env(cls, env: Any, **options: Any) -> "VisibilityPlanner":
        """The planner with the camera, limits, ``min_depth`` and ``dt`` of ``env`` (single or
        native vector env, or an :class:`~vservo_gym.policies.base.EnvParts`); ``options``
        (constructor arguments) take precedence."""
        return cls(**{**_planner_parts(env), **options})

    def _alloc(self, B: int, N: int) -> None:
        super()._alloc(B, N)
        self.filter.alloc(B, N)
        self.u_prev = np.zeros((B, 2))
        self.noise_ms = np.zeros(B)  # running mean square of the position innovation (m^2)

    def terminal_band(self, raw: np.ndarray, filtered: np.ndarray) -> np.ndarray:
        """``band_gain`` times the running RMS of the raw-minus-filtered position (the
        estimate's own noise), clipped to ``[goal_radius, band_max]``: at 0.3 px a few mm,
        at 2 px about a centimetre, so that the heading is aligned where the position's
        direction is noise (the tail law's bearing is undefined there)."""
        o = self.planner_options
        d2 = np.sum((raw[:, :2] - filtered[:, :2]) ** 2, axis=1)
        fresh = np.isfinite(d2)
        self.noise_ms = np.where(self._need_plan_start, np.where(fresh, d2, 0.0), self.noise_ms)
        self.noise_ms = np.where(fresh, (1 - o.band_rate) * self.noise_ms + o.band_rate * np.nan_to_num(d2), self.noise_ms)
        return np.clip(o.band_gain * np.sqrt(self.noise_ms), o.goal_radius, o.band_max)

    def _scale(self) -> np.ndarray:
        """``s = 1/X_i*`` per env: the online least squares, with the prior until the robot moved."""
        o, f = self.planner_options, self.filter
        w0 = o.prior_weight
        s = (f.scale_num + w0 / o.depth_prior) / (f.scale_den + w0)
        return np.where(s > 1e-3, s, 1.0 / o.depth_prior)

    @staticmethod
    def _metric_pose(theta: np.ndarray, t: np.ndarray, s: np.ndarray) -> np.ndarray:
        """``(B, 3)`` camera pose in metres from ``theta`` and ``t = T/X_i*`` at scale ``s``."""
        from vservo_gym.vision.estimation import pose_from_motion  # lazily, as the estimator (policies.base)

        h, pos = pose_from_motion(theta, t / s[:, None])
        return np.column_stack([pos, h])

    def estimated_state(self, theta: np.ndarray, t_f: np.ndarray, desired: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(pose (B, 3), points (B, N, 3), ok (B,))`` in metres from the filtered estimate."""
        s = self._scale()
        pose = self._metric_pose(theta, t_f, s)
        ik = self.filter.inv_kappa
        kappa = np.where(np.isfinite(ik) & (ik > 0), 1.0 / np.where(ik > 0, ik, 1.0), 1.0)
        X = kappa / s[:, None]  # X_j* (m)
        points = np.stack([X, X * desired[..., 0], X * desired[..., 1]], axis=-1)
        return pose, points, np.isfinite(pose).all(axis=1)

    def estimate(self, observation: Mapping[str, np.ndarray], episode_start: Any = None) -> tuple[Any, ...]:
        """Step 1 of the method alone: the filtered estimate of this frame, ``(pose (B, 3),
        points (B, N, 3), ok (B,), band (B,), single)`` (kept as :attr:`last_pose`,
        :attr:`last_band`); :meth:`predict` plans on it.  Without :meth:`predict`, tell the
        filter the commands applied with :meth:`executed` (the agents' state input,
        :class:`vservo_gym.rl.state.StateTracker`)."""
        o, single = self._batch(observation, episode_start)
        self._need_plan_start = self._need_start.copy()
        f, vis, des = o["features"], o["visible"].astype(bool), o["desired"]
        starts = np.flatnonzero(self._need_start)
        for k in starts:  # a new episode: the controlled point, the estimate forgotten
            self.index[k] = select_point(f[k], des[k], vis[k])
        self.t[starts], self.u_prev[starts] = 0.0, 0.0
        self.filter.start(starts)
        self._need_start[:] = False
        theta, t_i = self.filter.observe(f, des, vis, self.index, self.u_prev)
        t_f = self.filter.filter_t(t_i, self.u_prev)
        pose, points, ok = self.estimated_state(theta, t_f, o["desired"])
        band = self.terminal_band(self._metric_pose(theta, t_i, self._scale()), pose)  # raw against filtered
        self.last_pose, self.last_band = pose, band
        return pose, points, ok, band, single

    def predict(self, observation: Mapping[str, np.ndarray], state: Any = None,
                episode_start: Any = None, deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3-style predict (NEXT_STEP ``episode_start`` as in :class:`~vservo_gym.policies.AnalyticPolicy`)."""
        pose, points, ok, band, single = self.estimate(observation, episode_start)
        u = self._limit(self._plan(pose, points, self.u_prev, ok, band), self.u_prev)
        self.u_prev = u
        return self._finish(u, single, state)


class PlannerOracle(_PlannerMixin, _ServoBase):
    """The same planner on the **true** pose and scene (the ceiling of the approach; cheats).

    :param points_fn: returns the scene points ``(B, N, 3)`` (or ``(N, 3)``) in ``F*``.
    :param pose_fn: returns the true camera poses ``(B, 3)`` (or ``(3,)``).
    Other parameters as :class:`VisibilityPlanner`.  Build it with :meth:`from_env`.
    """

    def __init__(self, points_fn: Callable[[], np.ndarray], pose_fn: Callable[[], np.ndarray], dt: float = 0.1,
                 camera: Any = None, min_depth: float = 0.2, limits: Any = None, options: PlannerOptions | None = None,
                 action_space: Any = None, v_max: float | None = None, w_max: float | None = None) -> None:
        for name, fn in (("points_fn", points_fn), ("pose_fn", pose_fn)):
            if not callable(fn):
                raise TypeError(f"{name} must be a callable returning the true state, got {_got(fn)}")
        super().__init__(*_checked(dt=dt, v_max=v_max, w_max=w_max, action_space=action_space))
        self.points_fn, self.pose_fn = points_fn, pose_fn
        self._setup_planner(camera, min_depth, limits, options)

    @classmethod
    def from_env(cls, env: Any, **kwargs: Any) -> "PlannerOracle":
        """Oracle reading the true state of ``env`` (single env, or native vector env ``sim``);
        the env object passed must be the one stepped."""
        parts = env_parts(env)
        if parts.pose_fn is not None and parts.points_fn is not None:
            return cls(parts.points_fn, parts.pose_fn, **{**_planner_parts(parts), **kwargs})
        sim = env.unwrapped.sim
        return cls(lambda: np.asarray(sim.points, float), lambda: np.asarray(sim.pose, float), **{**_planner_parts(parts), **kwargs})

    def _alloc(self, B: int, N: int) -> None:
        super()._alloc(B, N)
        self.u_prev = np.zeros((B, 2))

    def predict(self, observation: Mapping[str, np.ndarray], state: Any = None,
                episode_start: Any = None, deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3-style predict; the observation gives only the batch size."""
        o, single = self._batch(observation, episode_start)
        B, N = o["features"].shape[:2]
        self._need_plan_start = self._need_start.copy()
        self.u_prev[self._need_start] = 0.0
        self._need_start[:] = False
        pose = np.asarray(self.pose_fn(), float).reshape(B, 3)
        points = np.broadcast_to(np.asarray(self.points_fn(), float).reshape(-1, N, 3), (B, N, 3))
        u = self._limit(self._plan(pose, points, self.u_prev, np.ones(B, bool)), self.u_prev)
        self.u_prev = u
        return self._finish(u, single, state)
