"""The compiled simulator's named vectors: its parameters, its state row and its outputs.

Each is one :class:`~vservo_gym.core.layout.Layout` (one ordered field list), bound to a
module-global namedtuple of indices that the ``@njit`` kernel (:mod:`vservo_gym.sim.kernel`)
reads as constants: ``p[I.dt]``, ``S[i, X.steps]``, ``of[F.reward, i]``.

* :data:`PARAMS`: one float64 row of :func:`pack_params` per env (the kernel takes a
  ``(B, P)`` matrix, gymnax's per-env ``EnvParams``), filled by name from a
  :class:`~vservo_gym.sim.ParkingConfig`; :func:`unpack_params` reads it back.
* :data:`STATE`: the scalar columns of an env's state row; the per-feature blocks follow
  (:func:`vservo_gym.sim.kernel.layout`).
* :data:`OUT_F`, :data:`OUT_B`, :data:`OUT_I`: the rows of the per-call float64, bool and
  int64 outputs.  ``time_to_reach``/``time_to_park``: s since the reset, inf until it
  happens (NaN would break Gymnasium's determinism check: NaN != NaN); ``reached``: the
  tolerance was entered at some step of the episode; ``parked``: inside and stopped for
  ``park_steps``; the five reward terms (:data:`REWARD_TERMS`, :mod:`vservo_gym.sim.reward`)
  follow the reward.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from vservo_gym.core.layout import Layout

__all__ = ["PARAMS", "STATE", "STATE_COLUMNS", "OUT_F", "OUT_B", "OUT_I", "REWARD_TERMS", "SCENE_BATCH",
           "pack_params", "unpack_params", "params_of"]

SCENE_BATCH = 4  #: random-scene candidates per scene counter

PARAMS = Layout(
    "dt", "camera_offset", "min_depth", "position_tol", "heading_tol", "terminate_on_success", "min_visible",
    "lost_steps", "min_distance2", "dense", "heading_weight", "effort_weight", "visibility_weight", "success_bonus",
    "failure_penalty", "v_max", "w_max",
    "dv", "dw",  # the most change of v, w in one step: a_v_max * dt, a_w_max * dt
    "sigma", "desired_sigma", "dropout", "latency",  # pixel noise of the frames / of the desired image
    "fu", "fv", "y_hi", "y_lo", "z_hi", "z_lo",  # focal lengths; the field of view less the margins (Eq. 5)
    "low_y", "low_z", "high_y", "high_z",  # the observation's bounds (clipping)
    "max_steps", "random", "parked_rule", "park_steps", "stop_v", "stop_w",  # max_steps 0: no truncation
    ("start", 3), ("jitter", 3),  # a fixed scene's start pose and its jitter
    # the random scene: points lo + span * u, |Z| at least min_abs_z; start start_lo + start_span * u;
    # scene_rounds counters of SCENE_BATCH candidates each
    ("scene_lo", 3), ("scene_span", 3), "min_abs_z", ("start_lo", 3), ("start_span", 3), "scene_rounds",
)

#: scalar columns of the state row; then points (3N), features (2N), visible (N), desired
#: image (2N), in field of view (N), and the latency buffer: features (2N), visible (N).
#: ``settle``: consecutive steps inside the tolerance and stopped; ``reach_step``/``park_step``:
#: the step of the first entry into the tolerance / of parking (-1: not yet)
STATE_COLUMNS = ("x", "y", "h", "v", "w", "potential", "nearest_x", "steps", "lost", "key0", "key1",
                 "stream0", "stream1", "episode", "settle", "reach_step", "park_step")
STATE = Layout(*STATE_COLUMNS)

#: the signed parts of the reward, in this order; they sum to it up to float rounding
REWARD_TERMS = ("progress", "effort", "visibility", "bonus", "penalty")
OUT_F = ("reward", "effort", "position_error", "heading_error", "time", "time_to_reach", "time_to_park",
         *(f"term_{t}" for t in REWARD_TERMS))
OUT_B = ("terminated", "truncated", "is_success", "reached", "parked")
OUT_I = ("failure", "n_visible")


def params_of(cfg: Any, camera: Any, fixed_scene: Any, max_episode_steps: int | None) -> dict[str, Any]:
    """The kernel's parameters by name from a :class:`~vservo_gym.sim.ParkingConfig`, its
    camera, its fixed scene (None: ``random``) and the truncation step (None: none)."""
    lim, s = cfg.limits, cfg.random_spec
    y_lo, y_hi, z_lo, z_hi = camera.image_box().tolist()  # the field of view (vservo_gym.core.geometry)
    low, high = camera.normalized_bounds()
    scene_lo = np.array([s.x_range[0], s.y_range[0], s.z_range[0]])
    start_lo = np.array([s.start_x[0], s.start_y[0], s.start_h[0]])
    return dict(
        dt=cfg.dt, camera_offset=cfg.camera_offset, min_depth=cfg.min_depth, position_tol=cfg.position_tol,
        heading_tol=cfg.heading_tol, terminate_on_success=cfg.terminate_on_success, min_visible=cfg.min_visible,
        lost_steps=cfg.lost_steps, min_distance2=cfg.min_distance**2, dense=cfg.reward_mode == "dense",
        heading_weight=cfg.heading_weight, effort_weight=cfg.effort_weight, visibility_weight=cfg.visibility_weight,
        success_bonus=cfg.success_bonus, failure_penalty=cfg.failure_penalty, v_max=lim.v_max, w_max=lim.w_max,
        dv=lim.a_v_max * cfg.dt, dw=lim.a_w_max * cfg.dt, sigma=cfg.noise_px, desired_sigma=cfg.desired_sigma,
        dropout=cfg.dropout, latency=cfg.latency_steps, fu=camera.fu, fv=camera.fv,
        y_hi=y_hi, y_lo=y_lo, z_hi=z_hi, z_lo=z_lo,
        low_y=low[0], low_z=low[1], high_y=high[0], high_z=high[1],
        max_steps=0 if max_episode_steps is None else max_episode_steps, random=fixed_scene is None,
        parked_rule=cfg.success_rule == "parked", park_steps=cfg.park_steps, stop_v=cfg.stop_speed,
        stop_w=cfg.stop_yaw_rate,
        start=np.zeros(3) if fixed_scene is None else fixed_scene.start_pose,
        jitter=np.zeros(3) if fixed_scene is None else fixed_scene.start_jitter,
        scene_lo=scene_lo, scene_span=np.array([s.x_range[1], s.y_range[1], s.z_range[1]]) - scene_lo,
        min_abs_z=s.min_abs_height, start_lo=start_lo,
        start_span=np.array([s.start_x[1], s.start_y[1], s.start_h[1]]) - start_lo,
        scene_rounds=max(1, -(-s.max_tries // SCENE_BATCH)),
    )


def pack_params(cfg: Any, camera: Any, fixed_scene: Any, max_episode_steps: int | None,
                out: np.ndarray | None = None) -> np.ndarray:
    """The kernel's parameter vector (:data:`PARAMS`) of a config (see :func:`params_of`),
    or ``out`` (a row or rows) filled in place."""
    return PARAMS.pack(out, **params_of(cfg, camera, fixed_scene, max_episode_steps))


def unpack_params(p: np.ndarray) -> Mapping[str, Any]:
    """A parameter vector's fields by name (floats; arrays for the width-3 fields)."""
    return PARAMS.unpack(p)
