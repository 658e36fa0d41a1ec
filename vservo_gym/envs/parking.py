"""``vservo/Parking-v1`` and ``vservo/ParkingGoal-v1``: image-based parking of a
differential-drive robot (Zhang, Fang, Liu, T-RO 2011)."""
from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from vservo_gym.envs.observation import ObservationConfig, Observer
from vservo_gym.sim import kernel as K
from vservo_gym.sim.params import REWARD_TERMS
from vservo_gym.sim.reward import goal_penalty, goal_reward, goal_reward_terms, image_error
from vservo_gym.sim import FAILURE_NAMES, ParkingConfig, ParkingSim
from vservo_gym.vision import checks

__all__ = ["ParkingEnv", "ParkingGoalEnv", "make_spaces", "check_options", "RESET_OPTIONS"]

#: the keys ``reset(options=...)`` understands: none yet (a typo must not be ignored silently)
RESET_OPTIONS: frozenset[str] = frozenset()


def check_options(options: Any) -> None:
    """``reset``'s ``options``: None or a dict of the keys of :data:`RESET_OPTIONS`."""
    if options is None:
        return
    if not isinstance(options, dict):
        raise TypeError(f"options must be None or a dict, got {type(options).__name__}")
    bad = sorted(map(repr, set(options) - RESET_OPTIONS))
    if bad:
        raise ValueError(f"options has unknown key(s) {', '.join(bad)}; supported: {sorted(RESET_OPTIONS) or 'none'}")


def check_render_mode(render_mode: Any, modes: list[str]) -> str | None:
    """``render_mode``: None or one of ``modes``."""
    return None if render_mode is None else checks.choice(render_mode, "render_mode", modes)


def make_spaces(sim: ParkingSim) -> tuple[spaces.Dict, spaces.Box]:
    """Observation and action spaces of one env (shared with the vector env)."""
    N = sim.N
    low = np.broadcast_to(sim.low, (N, 2)).astype(np.float32)
    high = np.broadcast_to(sim.high, (N, 2)).astype(np.float32)
    obs = spaces.Dict(
        {
            "features": spaces.Box(low, high, dtype=np.float32),
            "visible": spaces.MultiBinary(N),
            "desired": spaces.Box(low, high, dtype=np.float32),
        }
    )
    lim = sim.cfg.limits
    bound = np.array([lim.v_max, lim.w_max], dtype=np.float32)
    return obs, spaces.Box(-bound, bound, dtype=np.float32)


class ParkingEnv(gym.Env):
    r"""
    ## Description
    A differential-drive robot carries a pinhole camera whose optical axis points forward
    (Sec. II of Zhang, Fang, Liu, "Motion-Estimation-Based Visual Servoing of Nonholonomic
    Mobile Robots", IEEE T-RO 27(6), 2011).  The camera sees ``N`` static feature points;
    the task ("parking") is to bring the camera frame ``F`` onto the frame ``F*`` in which
    the *desired image* was taken, from images alone.  Frames: x forward (optical axis),
    y left, z up; the pose ``(x, y, h)`` is the camera's in ``F*``.

    ## Action Space
    ``Box([-v_max, -w_max], [v_max, w_max], float32)``: forward speed ``v`` (m/s) and yaw
    rate ``w`` (rad/s) of the wheel-axis midpoint.  Out-of-range actions are clipped to the
    speed limits, then to what the acceleration limits ``a_v_max``, ``a_w_max`` allow from
    the previous command (defaults within a Pioneer 3-DX's limits: 1 m/s, 1 rad/s,
    0.5 m/s^2, 100 deg/s^2, so that the default box is ``[-1, 1]^2``).  A NaN or infinite action raises ``ValueError``.  The motion over a step
    is the exact arc for constant ``(v, w)``.

    ## Observation Space
    ``Dict``:

    | key        | space                | meaning                                                  |
    |------------|----------------------|----------------------------------------------------------|
    | features   | Box(N, 2) float32    | current normalized ``(y, z) = (Y/X, Z/X)`` (Eq. 4), 0 where not visible |
    | visible    | MultiBinary(N)       | 1 where the feature is measured this frame               |
    | desired    | Box(N, 2) float32    | the desired image, measured once at reset (``desired_noise_px``, default ``noise_px``) |

    A feature is measured when it is in front of the camera, inside the image less
    ``margin_px`` and not dropped (probability ``dropout`` per feature and frame);
    measured pixels carry Gaussian noise of ``noise_px``; with ``latency_steps=1`` the
    observation is the previous frame's.

    ``observation=`` (:mod:`vservo_gym.envs.observation`) chooses what the env hands out:
    ``"features"`` (the table above, default), ``"frontend"`` (the same keys measured on a
    rendered camera image by the paper's colour-threshold front-end: a drop-in for every
    policy), ``"image"`` (``image`` and ``desired_image``, ``Box(h, w, 3)`` uint8 RGB at
    ``image_size``, default 84x84) or ``"image+frontend"`` (both); ``image_options`` and
    ``frontend_options`` set the discs, the sensor (noise, blur, exposure, motion blur) and
    the front-end's thresholds.  Registered: :data:`vservo_gym.PIXEL_IDS`.

    ## Rewards
    ``dense`` (default), with ``d`` the position error (m), ``a = |heading error|`` (rad),
    ``phi = d + heading_weight * a``, ``n_fov`` the features in the field of view::

        r = (phi_prev - phi) - dt * (effort_weight * ((v/v_max)^2 + (w/w_max)^2)
                                     + visibility_weight * (1 - n_fov / N))
            + success_bonus * is_success - failure_penalty * failed

    ``sparse``: ``r = is_success - 1``, plus the same bonus and penalty.

    ## Starting State
    The scene's start pose (``paper``: (-3.8 m, -0.5 m, 0)), plus a uniform jitter of
    ``start_jitter``; the ``random`` scene draws points and a start from which all are
    visible at every reset.

    ## Episode End
    * success (v1, ``success_rule="parked"``): the robot is *parked*: position error <=
      ``position_tol`` (0.05 m), heading error <= ``heading_tol`` (2 deg) and the applied
      command within ``stop_speed`` (0.02 m/s) and ``stop_yaw_rate`` (2 deg/s), for
      ``park_steps`` (10 = 1 s) steps in a row; ends the episode unless
      ``terminate_on_success=False`` (then ``is_success`` is whether it is parked now).
      ``success_rule="reached"`` (the v0 ids) counts any one step inside the tolerance.
    * failure (``info["failure"]``): fewer than ``min_visible`` (2) features in the field of
      view for ``lost_steps`` (10) consecutive steps (``features_lost``); the camera within
      ``min_distance`` (0.2 m) of a feature in the plane, or beyond the nearest feature's
      ``x*`` (``collision``).
    * truncation: ``max_episode_steps`` (1000 = 100 s at 10 Hz, enough for the paper's
      controller).

    ## Arguments
    ``gym.make("vservo/Parking-v1", scene="paper", noise_px=0.3, dropout=0.0, ...)``; every
    field of :class:`vservo_gym.sim.ParkingConfig` is a keyword: ``scene`` (name or
    :class:`~vservo_gym.sim.scenes.Scene`), ``n_features`` and ``random_spec`` (``random``
    scene), ``camera`` (override the scene's intrinsics), ``noise_px``,
    ``desired_noise_px`` (noise of the desired image; ``None`` = ``noise_px``), ``dropout``,
    ``latency_steps``, ``dt`` (0.1 s), ``v_max``/``w_max``/``a_v_max``/``a_w_max``,
    ``camera_offset`` (camera ahead of the axle, m), ``min_depth``, ``position_tol``,
    ``heading_tol``, ``terminate_on_success``, ``min_visible``, ``lost_steps``,
    ``min_distance``, ``reward_mode`` and the reward weights; ``observation``,
    ``image_size``, ``image_options``, ``frontend_options``
    (:class:`~vservo_gym.envs.observation.ObservationConfig`); and ``render_mode``
    (``"rgb_array"``: the camera image beside a top-down map; in the pixel modes what the
    policy sees: the full-resolution frame with the detected centroids over the true
    projections, or the small image enlarged).  Every value is checked
    for type and range (``TypeError``/``ValueError`` naming it; the table of
    :class:`~vservo_gym.sim.ParkingConfig`, generated from its field specs, lists what each
    allows; :class:`~vservo_gym.sim.kinematics.RobotLimits`,
    :class:`~vservo_gym.vision.camera.CameraIntrinsics`, :class:`~vservo_gym.sim.scenes.Scene` and
    :class:`~vservo_gym.sim.scenes.RandomSceneSpec` state theirs).  ``reset(seed=...)``
    takes None or an int >= 0, ``options`` None or ``{}`` (no reset options are supported);
    ``step`` before the first ``reset`` raises ``gymnasium.error.ResetNeeded``.

    ``info``: ``pose`` (x, y in m, wrapped h in rad), ``position_error`` (m),
    ``heading_error`` (rad, wrapped), ``n_visible``, ``is_success``, ``failure`` (name),
    ``time`` (s), ``effort`` (``(v/v_max)^2 + (w/w_max)^2`` of the applied command),
    ``command`` (the applied ``(v, w)`` after the limits), ``reached`` (the tolerance was
    entered at some step of the episode), ``parked`` (parked now, whatever ``success_rule``),
    ``time_to_reach`` and ``time_to_park`` (s from the reset to the first entry / to parking;
    inf until it happens), ``reward_terms`` (the reward's signed parts ``progress``,
    ``effort``, ``visibility``, ``bonus``, ``penalty``, summing to it up to rounding:
    :mod:`vservo_gym.sim.reward`) and, with ``randomize``, ``params`` (this episode's drawn
    values).  The vector env's ``info`` holds the same keys as arrays.

    Domain randomization: ``randomize={"noise_px": (0.0, 1.0), "dropout": (0.0, 0.2)}`` draws
    each listed real-valued field uniformly in ``[low, high]`` at every episode start, from the
    episode's counter-based key (:mod:`vservo_gym.sim.randomize`): the same seed gives the same
    draws, and vector env ``i`` draws what the single env seeded ``s + i`` draws.

    Debugging: the simulator is numba-compiled (cached on disk after the first run); with
    ``NUMBA_DISABLE_JIT=1`` in the environment the same code runs as plain Python.

    ## Vectorized environment
    ``gym.make_vec("vservo/Parking-v1", num_envs=B)`` returns
    :class:`~vservo_gym.envs.vector.ParkingVectorEnv`: the same compiled kernel looped over
    the envs (in parallel from 64 envs),
    Gymnasium 1.x next-step autoreset, and ``reset(seed=s)`` seeding env ``i`` with
    ``s + i``, so that env ``i`` follows exactly the single env seeded ``s + i``.

    ## Version History
    * v1 (0.7.0): same trajectories, observations, rewards and success for every seed;
      ``info`` gains ``reward_terms`` (progress, effort, visibility, bonus, penalty: they sum to
      the reward), and the new ``randomize={field: (low, high)}`` keyword draws per-episode
      values from the episode key (``info["params"]``; off by default).
    * v1 (0.6.0): success means parked (inside the tolerance and stopped for 1 s, see
      Episode End) instead of inside the tolerance at one step, so a pass through the goal no
      longer counts; ``info`` gains ``reached``, ``parked``, ``time_to_reach``,
      ``time_to_park``.  Scenes, noise and dynamics are those of v0 for the same seed.
      ``vservo/Parking-v0`` (``success_rule="reached"``) stays registered, unchanged.
    * v0 (0.5.0): ``observation=`` adds camera images and the front-end's features
      (:mod:`vservo_gym.envs.observation`); the default ``"features"`` is unchanged, the same
      trajectories for the same seeds.
    * v0 (0.4.0): stricter inputs, same dynamics and the same trajectories for every valid
      input: every argument is checked for type, finiteness and range (a ``TypeError`` /
      ``ValueError`` naming it); ``step`` before ``reset`` raises ``ResetNeeded``; ``reset``
      checks ``seed`` and ``options``; a ``RandomSceneSpec`` with no feasible draw is refused
      when the env is made.
    * v0 (0.2.0): one compiled kernel (:mod:`vservo_gym.sim.kernel`) steps the single and
      the vector env.  The noise bits were re-baselined once: episode keys now derive from a
      per-env stream key drawn at seeding (:mod:`vservo_gym.sim.noise`), the
      field-of-view test runs in normalized coordinates and the Box-Muller pairs are drawn
      only for measured features, so the same seed gives other (equally distributed) noise
      and random scenes than 0.1.0.  ``info`` gained ``command`` (the applied ``(v, w)``).
    * v0 (0.1.0): initial version.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, randomize: dict[str, tuple[float, float]] | None = None,
                 **kwargs: Any) -> None:
        observation = ObservationConfig.pop_from(kwargs)
        config = ParkingConfig.from_kwargs(**kwargs)
        self.render_mode = check_render_mode(render_mode, self.metadata["render_modes"])
        # the vector env's kernel, B = 1
        self.sim = ParkingSim(config, 1, reuse_scalars=True, randomize=randomize)
        self.observer = Observer(observation, self.sim)
        self._zero = np.zeros(1, np.intp)
        self._seeded = False  # the episode stream is drawn from np_random at the first or a seeded reset
        self._started = False  # before the first reset the state is zeros: a step would "collide" at the goal
        features, self.action_space = make_spaces(self.sim)
        self.observation_space = self.observer.space(features)
        self._trail: list[np.ndarray] = []

    # Public read-only views of the simulator for policies that cheat (oracle) and plots.
    @property
    def scene_points(self) -> np.ndarray:
        """``(N, 3)`` feature points of the current episode in ``F*``."""
        return self.sim.points[0]

    @property
    def pose(self) -> np.ndarray:
        """True camera pose ``(x, y, h)`` in ``F*`` (h not wrapped)."""
        return self.sim.S[0, :3].copy()

    @property
    def config(self) -> ParkingConfig:
        """The env's :class:`~vservo_gym.sim.ParkingConfig` (the simulator's); assigning one
        (domain randomization, curricula) takes effect at the next reset or step."""
        return self.sim.cfg

    @config.setter
    def config(self, config: ParkingConfig) -> None:
        self.sim.cfg = config

    @property
    def observation_config(self) -> ObservationConfig:
        """What the env observes (:mod:`vservo_gym.envs.observation`)."""
        return self.observer.config

    def _obs(self, last: dict[str, np.ndarray], reset: bool = False) -> dict[str, np.ndarray]:
        return self.observer.observe(last, self._zero, self._zero if reset else None, batched=False)

    def _info(self, last: dict[str, np.ndarray], success: bool, failure: int, n_visible: int, time: float,
              effort: float, pos: float, head: float, reached: bool, parked: bool, time_to_reach: float,
              time_to_park: float, *terms: float) -> dict[str, Any]:
        """The ``info`` dict (the class docstring's keys): ``pose`` and ``command`` views of
        the kernel's fresh pose row, the rest the kernel's scalars (``terms``: the reward's,
        in :data:`~vservo_gym.sim.params.REWARD_TERMS` order)."""
        pose = last["pose"][0]
        info = {"pose": pose[:3], "position_error": pos, "heading_error": head, "n_visible": n_visible,
                "is_success": success, "failure": FAILURE_NAMES[failure], "time": time, "effort": effort,
                "command": pose[3:], "reached": reached, "parked": parked, "time_to_reach": time_to_reach,
                "time_to_park": time_to_park, "reward_terms": dict(zip(REWARD_TERMS, terms))}
        if self.sim.randomize:
            info["params"] = {k: float(v[0]) for k, v in self.sim.drawn.items()}
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``seed`` is None or an int >= 0, ``options`` None or ``{}`` (no
        options are supported: unknown keys raise)."""
        seed = checks.seed(seed)
        check_options(options)
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            self.sim.seed_envs(self._zero, [self.np_random])
            self._seeded = True
        last = self.sim.reset_envs(self._zero)
        self._started = True
        self._trail = [self.pose[:2]]
        f, (failure, n_visible) = last["of"][:, 0].tolist(), last["oi"][:, 0].tolist()
        F = K.F
        ob = last["ob"][:, 0].tolist()
        info = self._info(last, ob[K.B.is_success], failure, n_visible, f[F.time], f[F.effort], f[F.position_error],
                          f[F.heading_error], ob[K.B.reached], ob[K.B.parked], f[F.time_to_reach], f[F.time_to_park],
                          *f[F.term_progress : F.term_penalty + 1])
        return self._obs(last, reset=True), info

    def step(self, action):
        if not self._started:
            raise ResetNeeded("Cannot call ParkingEnv.step() before calling reset()")
        reward, terminated, *scalars = self.sim.step_one(action)
        if self.render_mode is not None:
            self._trail.append(self.pose[:2])
        last = self.sim.last
        return self._obs(last), reward, terminated, False, self._info(last, *scalars)

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; pass render_mode='rgb_array' to gym.make")
            return None
        if self.observer.config.pixels:
            return self.observer.frame()
        from vservo_gym.envs.rendering import render_frame

        s = self.sim
        pos, head = s.errors()
        text = f"t={s.steps[0] * self.config.dt:5.1f}s  d={pos[0]:.3f}m  h={np.rad2deg(head[0]):+.1f}deg"
        uv, uv_star = s.pixels(s.features[0], s.visible[0]), s.pixels(s.desired[0], np.ones(s.N, bool))
        return render_frame(s.camera, s.points[0], s.pose[0], np.array(self._trail), uv, s.visible[0], uv_star, text)


class ParkingGoalEnv(ParkingEnv):
    r"""``vservo/ParkingGoal-v1``: :class:`ParkingEnv` as a goal-conditioned env for HER.

    ``observation``, ``achieved_goal`` and ``desired_goal`` are flat ``Box(3N)``:
    ``[y_1, z_1, ..., y_N, z_N, visible_1, ..., visible_N]`` of the current image (the
    first two) and of the desired image (the last, all visible).  Termination and
    ``info["is_success"]`` are those of ``Parking-v1`` (true pose); the reward is computed in
    image space so that relabelled goals make sense, by :meth:`compute_reward` (batched),
    which returns exactly what ``step`` returned::

        e = sqrt(mean over features visible in both of |f_achieved - f_desired|^2)
        missing = fraction of the goal's features that are not visible now
        dense:  r = -(e / image_scale + missing) - penalty
        sparse: r = -(e > image_tol or missing > 0) - penalty

    where ``penalty = info["penalty"] = failure_penalty * failed + dt * effort_weight * effort``
    (0 where an info carries no ``"penalty"``: SB3's HER buffer passes empty infos unless
    ``copy_info_dict=True``, and then relabelled rewards lack the penalties).
    Defaults ``image_tol = 0.005`` (3.5 px at f = 700) and ``image_scale = 0.1``; the
    default reward mode here is ``sparse``.
    """

    def __init__(self, render_mode: str | None = None, image_tol: float = 0.005, image_scale: float = 0.1, **kwargs: Any):
        kwargs.setdefault("reward_mode", "sparse")
        if kwargs.get("observation", "features") not in ("features", "frontend"):
            raise ValueError(f"ParkingGoalEnv: observation must be 'features' or 'frontend', got {kwargs['observation']!r}")
        super().__init__(render_mode=render_mode, **kwargs)
        # normalized image units: 1 is 45 deg off axis, far beyond any sane tolerance or scale
        self.image_tol = checks.real(image_tol, "image_tol", 0.0, 1.0, low_open=True, unit="normalized image units")
        self.image_scale = checks.real(image_scale, "image_scale", 0.0, 10.0, low_open=True, unit="normalized image units")
        N = self.sim.N
        lo = np.concatenate([np.tile(self.sim.low, N), np.zeros(N)]).astype(np.float32)
        hi = np.concatenate([np.tile(self.sim.high, N), np.ones(N)]).astype(np.float32)
        box = lambda: spaces.Box(lo, hi, dtype=np.float32)  # noqa: E731
        self.observation_space = spaces.Dict({"observation": box(), "achieved_goal": box(), "desired_goal": box()})

    def _obs(self, out: dict[str, np.ndarray], reset: bool = False) -> dict[str, np.ndarray]:
        o = super()._obs(out, reset)
        cur = np.concatenate([o["features"].ravel(), o["visible"]]).astype(np.float32)
        goal = np.concatenate([o["desired"].ravel(), np.ones(self.sim.N, np.float32)])
        return {"observation": cur, "achieved_goal": cur.copy(), "desired_goal": goal}

    def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray | float:
        single = np.ndim(achieved_goal) == 1
        if isinstance(info, dict):
            penalty = np.atleast_1d(np.asarray(info.get("penalty", 0.0), dtype=np.float64))
        else:
            penalty = np.array([i.get("penalty", 0.0) for i in info], dtype=np.float64)
        r = goal_reward(achieved_goal, desired_goal, penalty, self.sim.N, self.config.reward_mode == "dense",
                        self.image_tol, self.image_scale)
        return float(r[0]) if single else r

    def step(self, action):
        obs, _, terminated, truncated, info = super().step(action)
        cfg = self.sim.env_config(0)  # with this episode's randomized values, if any
        failed = info["failure"] != "none"
        info["penalty"] = goal_penalty(failed, info["effort"], cfg.dt, cfg.effort_weight, cfg.failure_penalty)
        error = image_error(obs["achieved_goal"], obs["desired_goal"], self.sim.N)  # once, for the reward and its terms
        reward = float(goal_reward(obs["achieved_goal"], obs["desired_goal"], np.atleast_1d(info["penalty"]), self.sim.N,
                                   self.config.reward_mode == "dense", self.image_tol, self.image_scale, error=error)[0])
        terms = goal_reward_terms(obs["achieved_goal"], obs["desired_goal"], failed, info["effort"], self.sim.N,
                                  cfg.reward_mode == "dense", self.image_tol, self.image_scale, cfg.dt,
                                  cfg.effort_weight, cfg.failure_penalty, error=error)
        info["reward_terms"] = {k: float(v[0]) for k, v in terms.items()}
        return obs, reward, terminated, truncated, info


# --------------------------------------------------------------------------- gym.make entry points
def made(cls: type[ParkingEnv], **kwargs: Any) -> gym.Env:
    """``cls(**kwargs)`` as ``gym.make`` builds it, for the registered ids (entry points are
    functions, not the classes: for a class, Gymnasium reads its ``metadata`` and calls
    ``render_mode.endswith`` before the env can check the value, so ``render_mode=5`` was an
    ``AttributeError``; for a function it skips that, and the env names ``render_mode`` in one line).
    The render wrappers ``gym.make`` adds for a class are added here: ``"human"`` is
    ``HumanRendering`` over ``"rgb_array"`` and ``"rgb_array_list"`` is ``RenderCollection``."""
    mode, native = kwargs.get("render_mode"), cls.metadata["render_modes"]
    if not isinstance(mode, str):  # None, or a wrong type that the env names
        return cls(**kwargs)
    if mode == "human" and "human" not in native:
        from gymnasium.wrappers import HumanRendering

        return HumanRendering(cls(**{**kwargs, "render_mode": "rgb_array"}))
    if mode.endswith("_list") and mode not in native and mode[:-5] in native:
        from gymnasium.wrappers import RenderCollection

        return RenderCollection(cls(**{**kwargs, "render_mode": mode[:-5]}))
    return cls(**kwargs)


def make_parking_env(**kwargs: Any) -> gym.Env:
    """Entry point of ``vservo/Parking-v*``: :class:`ParkingEnv` (see :func:`made`)."""
    return made(ParkingEnv, **kwargs)


def make_parking_goal_env(**kwargs: Any) -> gym.Env:
    """Entry point of ``vservo/ParkingGoal-v*``: :class:`ParkingGoalEnv` (see :func:`made`)."""
    return made(ParkingGoalEnv, **kwargs)
