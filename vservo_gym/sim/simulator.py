"""The simulator shared by :class:`ParkingEnv` and :class:`ParkingVectorEnv`.

:class:`ParkingConfig` is every parameter, validated; :class:`ParkingSim` holds the state
of ``B`` robots (``B = 1`` for the single env) in a few arrays and advances them with the
compiled kernel of :mod:`vservo_gym.sim.kernel` (its docstring states the measurement model).
Both envs call the same kernel, so their physics, measurement and reward are one code
(the layout of gymnax: one pure per-env step over frozen parameters, batched by a loop).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from vservo_gym.core import fields as F
from vservo_gym.core.geometry import wrap_angle  # re-exported: vservo_gym.sim.wrap_angle
from vservo_gym.sim import kernel as K
from vservo_gym.vision.camera import CameraIntrinsics
from vservo_gym.sim.kinematics import RobotLimits
from vservo_gym.sim.noise import draw_key
from vservo_gym.sim.threads import BuildChooser
from vservo_gym.sim.randomize import check_randomize, config_with, drawn_config, field_value, slot_of
from vservo_gym.sim.scenes import MAX_FEATURES, PAPER_CAMERA, SCENE_NAMES, RandomSceneSpec, Scene, _visible_from, make_scene
from vservo_gym.vision import checks

__all__ = ["ParkingConfig", "ParkingSim", "wrap_angle", "as_actions", "FAILURE_NAMES", "SUCCESS_RULES"]

FAILURE_NAMES = ("none", "features_lost", "collision")


def as_actions(action, shape: tuple[int, ...], layout: str) -> np.ndarray:
    """``action`` as a float64 array of exactly ``shape`` (a (2, B) stack would silently swap
    v and w across envs); real numbers only: strings, bools, complex numbers and objects
    raise ``TypeError`` instead of being cast (``'1'`` would become 1.0)."""
    try:
        a = np.asarray(action)
    except ValueError:  # ragged nested lists
        raise ValueError(f"action must have shape {shape}{layout}, got a ragged {type(action).__name__}") from None
    if a.dtype.kind not in "iuf":
        raise TypeError(f"action must be real numbers (v, w), got dtype {a.dtype} ({type(action).__name__})")
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape}{layout}, got shape {a.shape}")
    if a.dtype == np.longdouble:
        with np.errstate(over="ignore"):  # beyond float64 it becomes inf: the kernel rejects it as not finite
            return a.astype(np.float64)
    return a.astype(np.float64, copy=False)


SUCCESS_RULES = ("parked", "reached")  #: v1's and v0's meaning of ``is_success``
_WEIGHT = {"low": 0.0, "high": 1e6}  # the reward weights


@F.specified()
@dataclass(frozen=True)
class ParkingConfig:
    """Every parameter of the simulation, checked on construction: ``TypeError`` for a
    value of the wrong type, ``ValueError`` outside its range, both naming the parameter
    and what it allows.  See the env docstring for their meaning.  The table comes from the
    field specs (:mod:`vservo_gym.core.fields`), the one place each range is declared:

    {spec_table}

    Reals are ints, floats or numpy scalars (not bools, strings or arrays), ints are ints
    or numpy ints (not bools, not ``2.0``); they are stored as Python floats and ints.
    """

    scene: str | Scene = F.custom("paper", f"a Scene or one of {', '.join(SCENE_NAMES)}")
    n_features: int = F.integer(4, 2, MAX_FEATURES, doc="random scenes")
    random_spec: RandomSceneSpec = F.instance(None, RandomSceneSpec, factory=RandomSceneSpec,
                                              doc="point and start ranges of random scenes (m, rad); refused at make "
                                                  "when more than one seed in a million would find no scene (the message "
                                                  "gives the estimated fraction and a ``max_tries`` that works)")
    camera: CameraIntrinsics | None = F.instance(None, CameraIntrinsics, none_ok=True,
                                                   doc="fu, fv in [1, 1e5] px, u0, v0 inside the image; None: the scene's")
    noise_px: float = F.real(0.3, 0.0, 100.0, unit="pixels", doc="Gaussian pixel noise")
    desired_noise_px: float | None = F.real(None, 0.0, 100.0, unit="pixels, or None", none_ok=True, none_said=False,
                                            doc="the desired image's; None: ``noise_px``")
    dropout: float = F.real(0.0, 0.0, 1.0, doc="per feature and frame")
    latency_steps: int = F.integer(0, 0, 1, doc="frames")
    dt: float = F.real(0.1, 0.0, 1.0, low_open=True, unit="seconds")
    limits: RobotLimits = F.instance(None, RobotLimits, factory=RobotLimits, doc="``v_max``, ``w_max``, ``a_v_max``, ``a_w_max``")
    camera_offset: float = F.real(0.0, -1.0, 1.0, unit="metres", doc="camera ahead of the wheel axis")
    min_depth: float = F.real(0.2, 0.0, 10.0, low_open=True, unit="metres",
                              doc="a feature nearer than this is not seen; below the random scene's ``x_range`` high end")
    position_tol: float = F.real(0.05, 0.0, 10.0, low_open=True, unit="metres")
    heading_tol: float = F.real(float(np.deg2rad(2.0)), 0.0, float(np.pi), low_open=True, unit="radians", doc="2 deg")
    terminate_on_success: bool = F.boolean(True)
    success_rule: str = F.choice("parked", SUCCESS_RULES, doc="v1 or v0")
    park_steps: int = F.integer(10, 1, 1_000_000, doc="steps (the dwell: 1 s at 10 Hz)")
    stop_speed: float = F.real(0.02, 0.0, 10.0, unit="m/s")
    stop_yaw_rate: float = F.real(float(np.deg2rad(2.0)), 0.0, 20.0, unit="rad/s", doc="2 deg/s")
    min_visible: int = F.custom(2, "int in [0, number of features]")
    lost_steps: int = F.integer(10, 1, 1_000_000, doc="steps")
    min_distance: float = F.real(0.2, 0.0, 10.0, unit="metres", doc="nearer to a feature is a collision")
    reward_mode: str = F.choice("dense", ("dense", "sparse"))
    heading_weight: float = F.real(0.5, **_WEIGHT)
    effort_weight: float = F.real(0.05, **_WEIGHT)
    visibility_weight: float = F.real(0.5, **_WEIGHT)
    success_bonus: float = F.real(10.0, **_WEIGHT)
    failure_penalty: float = F.real(10.0, **_WEIGHT)

    def __post_init__(self) -> None:
        if not isinstance(self.scene, (str, Scene)):
            raise TypeError(f"scene must be a name in {SCENE_NAMES} or a Scene, got {type(self.scene).__name__}")
        F.validate(self)
        scene = self.fixed_scene()  # raises on an unknown name or a bad scene
        if self.scene == "random" and self.random_spec.x_range[1] <= self.min_depth:  # no draw could ever be seen
            raise ValueError(f"min_depth must be below random_spec.x_range's high end {self.random_spec.x_range[1]} m, "
                             f"got {self.min_depth!r}")
        # more than the scene's features would count every frame as lost
        n = self.n_features if scene is None else scene.n_features
        checks.put(self, "min_visible", checks.integer(self.min_visible, "min_visible", 0, n, unit="features in view"))

    @classmethod
    def from_kwargs(cls, **kwargs) -> "ParkingConfig":
        """Build from env keyword arguments; ``v_max``, ``w_max``, ``a_v_max``, ``a_w_max``
        go to :class:`RobotLimits`; unknown names raise ``TypeError`` listing the valid ones."""
        lim = {k: kwargs.pop(k) for k in ("v_max", "w_max", "a_v_max", "a_w_max") if k in kwargs}
        if lim:  # on top of the limits passed, if any
            base = kwargs.get("limits")
            kwargs["limits"] = RobotLimits(**{**(base if isinstance(base, RobotLimits) else RobotLimits()).__dict__, **lim})
        valid = {f.name for f in fields(cls)}
        bad = set(kwargs) - valid
        if bad:
            raise TypeError(f"unknown parameter(s) {sorted(bad)}; valid: {sorted(valid | set(lim) | {'v_max', 'w_max', 'a_v_max', 'a_w_max'})}")
        return cls(**kwargs)

    @property
    def desired_sigma(self) -> float:
        """Pixel noise of the desired image: ``desired_noise_px``, or ``noise_px`` if None."""
        return self.noise_px if self.desired_noise_px is None else self.desired_noise_px

    def fixed_scene(self) -> Scene | None:
        """The scene with ``camera`` applied, or ``None`` for ``random`` (drawn per episode)."""
        if self.scene == "random":
            return None
        return make_scene(self.scene, self.min_depth, **({"camera": self.camera} if self.camera is not None else {}))

    @property
    def effective_camera(self) -> CameraIntrinsics:
        """The camera in use: the fixed scene's (with the ``camera`` override applied), or
        for ``random`` the override or the paper's intrinsics."""
        scene = self.fixed_scene()
        return scene.camera if scene is not None else (self.camera or PAPER_CAMERA)

    @property
    def num_features(self) -> int:
        scene = self.fixed_scene()
        return scene.n_features if scene is not None else self.n_features


#: a RandomSceneSpec whose seeds fail more often than this is refused at make time
PROBE_MAX_FAIL = 1e-6
_PROBE_CALL = K.PARALLEL_MIN_ENVS - 1  # keys per kernel call: the serial build (no thread pool start-up)


def feasibility(params: np.ndarray, width: int, N: int, camera: CameraIntrinsics, min_depth: float,
                hits_wanted: int = 100, keys_min: int = 16384) -> tuple[float, int, int, float]:
    """How often the kernel's own scene sampler fails for a random-scene ``params`` (one
    :data:`~vservo_gym.sim.params.PARAMS` row): it draws ``SCENE_BATCH`` candidates per batch,
    up to ``max_tries`` of them, so with ``q`` the chance that one batch holds a valid scene a
    seed fails with chance ``(1 - q)^batches``.  ``q`` is estimated from one batch per fixed
    key (the same verdict every time): until 30 hits show the spec clearly feasible (one
    kernel call of 63 keys for the default spec, ~30 us), else until ``hits_wanted`` hits or
    ``max(batches, keys_min)`` keys.  Returns (failure chance, hits, keys, the fraction of
    failed keys whose last candidate had a point out of view at the goal)."""
    batches = int(params[K.I.scene_rounds])
    P = params[None].copy()  # one row: the kernel reads it for every env
    P[0, K.I.scene_rounds] = 1.0  # one batch per key
    S, idx = np.zeros((_PROBE_CALL, width)), np.arange(_PROBE_CALL)
    outs = (np.empty((len(K.OUT_F), _PROBE_CALL)), np.empty((len(K.OUT_B), _PROBE_CALL), dtype=bool),
            np.empty((len(K.OUT_I), _PROBE_CALL), dtype=np.int64), np.empty((_PROBE_CALL, 5)),
            np.empty((_PROBE_CALL, N, 2), dtype=np.float32), np.empty((_PROBE_CALL, N), dtype=np.int8),
            np.empty((_PROBE_CALL, N, 2), dtype=np.float32))
    o_pts = K.layout(N)[0]
    hits = keys = misses = goal = 0
    fail = 1.0
    while hits < hits_wanted and keys < max(batches, keys_min) and not (hits >= 30 and fail <= PROBE_MAX_FAIL * 1e-3):
        S[:] = 0.0
        # key0 stays -1 where no scene was found
        S[:, K.C.stream0], S[:, K.C.stream1], S[:, K.C.key0] = 12345.0 + keys + idx, 67890.0, -1.0
        K.reset_batch(idx, P, S, *outs)
        bad = S[:, K.C.key0] < 0
        hits, keys, misses = hits + int((~bad).sum()), keys + _PROBE_CALL, misses + int(bad.sum())
        if bad.any():  # why: the failed keys' last candidates at the goal (for the message only)
            pts = S[bad, o_pts:o_pts + 3 * N].reshape(-1, N, 3)
            goal += int((~_visible_from(pts, np.zeros(3), camera, min_depth).all(axis=1)).sum())
        fail = (1.0 - hits / keys) ** batches
    return fail, hits, keys, goal / max(misses, 1)


class ParkingSim:
    """State of ``num_envs`` robots, advanced by :mod:`vservo_gym.sim.kernel`.

    The state is one float64 row per env (:data:`vservo_gym.sim.params.STATE_COLUMNS`, then the
    points, the last measurement, the desired image and the latency buffer); the
    properties below are copies of its parts.  The parameters are one row per env too
    (:attr:`params`, ``(B, P)``, :data:`vservo_gym.sim.params.PARAMS`), each packed from that
    env's config: :attr:`cfg` (assigning one gives it to every env) or its own
    (:meth:`set_env_configs`), and, with ``randomize`` (:mod:`vservo_gym.sim.randomize`),
    the values drawn for its episode (:attr:`drawn`).

    Randomness: seeding an env draws one stream key from its generator (its
    ``np_random``); each episode's random scene, start jitter, measurement noise and
    randomized parameters are then counter-based functions of the stream key and the
    episode count (:mod:`vservo_gym.sim.noise`), so the result for an env does not depend on
    the batch it is in.

    ``max_episode_steps`` (vector env only) makes the kernel report truncation.  With
    ``reuse_scalars`` the float, bool and int outputs (``of``, ``ob``, ``oi``) are
    overwritten at every call instead of fresh (the single env turns them into Python
    scalars at once).  Assigning ``cfg`` (curricula) takes effect at the next reset or step;
    the scene kind, camera and number of features must stay the same.
    """

    def __init__(self, config: ParkingConfig, num_envs: int = 1, max_episode_steps: int | None = None,
                 reuse_scalars: bool = False, randomize: dict[str, tuple[float, float]] | None = None,
                 num_threads: int | None = None) -> None:
        self.B = B = int(num_envs)
        #: serial or parallel build per step, measured (vservo_gym.sim.threads)
        self.threads = BuildChooser(B >= K.PARALLEL_MIN_ENVS, num_threads)
        self._max_steps = max_episode_steps
        self.camera = config.effective_camera
        self.N = N = config.num_features
        self.low, self.high = self.camera.normalized_bounds()
        self.S = np.zeros((B, K.state_width(N)))
        self.params = np.zeros((B, K.PARAMS.size))
        self._cols = dict(zip(("pts", "feat", "vis", "des", "fov"), K.layout(N)[:5]))
        self.needs_reset = np.zeros(B, dtype=bool)
        self.last: dict[str, np.ndarray] = {}
        self._probed: set = set()
        self._cfg = None
        self._randomize: dict[str, tuple[float, float]] | None = None
        self.cfg = config
        self.randomize = randomize
        self._scalars = self._outputs()[:3] if reuse_scalars else None
        self._step_one = None  # step_one's compiled function (kernel.entry_point), at the first step
        self._obs_shape = (B, N, 2)

    @property
    def cfg(self) -> ParkingConfig:
        """The config shared by the envs (each env's own: :meth:`env_config`)."""
        return self._cfg

    @cfg.setter
    def cfg(self, config: ParkingConfig) -> None:
        checks.instance(config, "config", ParkingConfig)
        self._compatible(config, "a new cfg")
        self._cfg = config
        self._fixed_scene = config.fixed_scene()
        if self._fixed_scene is not None:
            self._block("pts", 3)[:] = self._fixed_scene.points
        K.pack_params(config, self.camera, self._fixed_scene, self._max_steps, out=self.params)
        self._shared = not self._randomize  # every row the same: the kernel reads one
        self._bases = [config] * self.B  # each env's config before its randomized values
        self._configs = list(self._bases)  # each env's config as packed in its row
        self._probe_random_scene(config)
        if self._randomize:  # this episode's draws, on the new config
            self._apply_draws(np.arange(self.B))

    def _compatible(self, config: ParkingConfig, what: str) -> None:
        if self._cfg is not None and (config.num_features != self.N or config.effective_camera != self.camera or (
                (config.scene == "random") != (self._cfg.scene == "random"))):
            raise ValueError(f"{what} must keep the scene kind, the camera and the number of features")

    def env_config(self, i: int) -> ParkingConfig:
        """The config env ``i``'s parameter row holds (its own, with this episode's draws)."""
        return self._configs[self._indices(i)[0]]

    def set_env_configs(self, idx, config: ParkingConfig) -> None:
        """Give the envs ``idx`` their own ``config`` (gymnax's per-env ``EnvParams``), from
        their next reset or step.  It must keep what the envs share: the scene kind, its
        points, the camera, the number of features and ``v_max``/``w_max`` (the action space)."""
        checks.instance(config, "config", ParkingConfig)
        self._compatible(config, "a per-env config")
        scene = config.fixed_scene()
        if scene is not None and not np.array_equal(scene.points, self._fixed_scene.points):
            raise ValueError("a per-env config must keep the scene's points (the scene is shared by the envs)")
        lim, shared = config.limits, self._cfg.limits
        if (lim.v_max, lim.w_max) != (shared.v_max, shared.w_max):
            raise ValueError(f"a per-env config must keep v_max {shared.v_max} and w_max {shared.w_max} "
                             f"(the action space is shared), got {lim.v_max}, {lim.w_max}")
        idx = self._indices(idx)
        self._probe_random_scene(config)
        self.params[idx] = K.pack_params(config, self.camera, scene, self._max_steps)
        self._shared = False
        for i in idx.tolist():
            self._bases[i] = self._configs[i] = config
        if self._randomize:
            self._apply_draws(idx)

    def _indices(self, idx) -> np.ndarray:
        a = np.asarray(idx)
        if a.dtype.kind not in "iu" or a.ndim > 1 or not ((a >= 0) & (a < self.B)).all():
            raise ValueError(f"env indices must be ints in [0, {self.B}), got {idx!r}")
        return a.astype(np.intp).reshape(-1)

    def _rows(self) -> np.ndarray:
        """The parameter rows the kernel reads: all, or one while every env shares it."""
        return self.params[:1] if self._shared else self.params

    # ----------------------------------------------------------------- domain randomization
    @property
    def randomize(self) -> dict[str, tuple[float, float]] | None:
        """``{field: (low, high)}`` drawn per env at each episode start, or None
        (:mod:`vservo_gym.sim.randomize`); assigning one takes effect at the next episode."""
        return self._randomize

    @randomize.setter
    def randomize(self, spec: dict[str, tuple[float, float]] | None) -> None:
        spec = None if spec is None or spec == {} else check_randomize(spec, self._cfg)
        if spec and self._cfg.scene == "random":  # the feasibility probe of both ends
            for end in (0, 1):
                self._probe_random_scene(config_with(self._cfg, **{k: b[end] for k, b in spec.items()}))
        self._randomize = spec
        self._shared = self._shared and not spec
        self._slots = np.array([slot_of(k) for k in spec or ()], dtype=np.uint64)
        self.drawn = {k: np.full(self.B, float(field_value(self._cfg, k))) for k in spec or ()}

    def _draw(self, idx: np.ndarray) -> None:
        """Draw the randomized fields of the envs ``idx`` for their next episode."""
        u = K.episode_uniforms(self.S, idx, self._slots, np.empty((idx.size, self._slots.size)))
        for j, (name, (lo, hi)) in enumerate(self._randomize.items()):
            self.drawn[name][idx] = lo + (hi - lo) * u[:, j]
        self._apply_draws(idx)

    def _apply_draws(self, idx: np.ndarray) -> None:
        names = list(self._randomize)
        for i in idx.tolist():
            cfg = drawn_config(self._bases[i], **{k: float(self.drawn[k][i]) for k in names})
            self._configs[i] = cfg
            self.params[i] = K.pack_params(cfg, self.camera, self._fixed_scene, self._max_steps)

    def _probe_random_scene(self, config: ParkingConfig) -> None:
        """Refuse, naming the spec, a ``RandomSceneSpec`` whose seeds would fail at a reset
        (no draw of ``max_tries`` with every point in view at the goal and at the start):
        :func:`feasibility` estimates how often."""
        key = (config.random_spec, config.min_depth, config.n_features)
        if config.scene != "random" or key in self._probed:
            return
        params = K.pack_params(config, self.camera, None, self._max_steps)
        fail, hits, keys, at_goal = feasibility(params, self.S.shape[1], self.N, self.camera, config.min_depth)
        if fail > PROBE_MAX_FAIL:
            spec, batches = config.random_spec, int(params[K.I.scene_rounds])
            why = ("a point outside the image at the goal: widen x_range / y_range / z_range toward the camera's field of view"
                   if at_goal >= 0.5 else "a point out of view from the start: widen or move start_x / start_y / start_h")
            q = hits / keys
            tries = K.SCENE_BATCH * math.ceil(math.log(PROBE_MAX_FAIL) / math.log1p(-q)) if 0 < q < 1 else 0
            more = f", or raise max_tries to {tries}" if 0 < tries <= 1_000_000 else ""
            pct = np.format_float_positional(100 * fail, precision=2, fractional=False, trim="-")
            raise ValueError(f"random_spec {spec.short()}: about {pct} % of seeds give no valid scene "
                             f"({hits} of {keys} fixed-seed draws of {K.SCENE_BATCH} candidates held one with all {self.N} "
                             f"points in view at the goal and at the start, a seed gets {batches} draws; most candidates have "
                             f"{why}{more})")
        self._probed.add(key)

    # ----------------------------------------------------------------- views
    def _block(self, name: str, width: int) -> np.ndarray:
        o = self._cols[name]
        return self.S[:, o : o + width * self.N].reshape(self.B, self.N, width) if width > 1 else self.S[:, o : o + self.N]

    @property
    def points(self) -> np.ndarray:
        """``(B, N, 3)`` feature points of each env's episode in ``F*``."""
        return self._block("pts", 3).copy()

    def points_of(self, idx) -> np.ndarray:
        """``(len(idx), N, 3)`` feature points of the envs ``idx`` (a copy of those rows only)."""
        o = self._cols["pts"]
        return self.S[idx, o : o + 3 * self.N].reshape(-1, self.N, 3)

    @property
    def pose(self) -> np.ndarray:
        """``(B, 3)`` camera poses ``(x, y, h)`` in ``F*``, h not wrapped."""
        return self.S[:, K.C.x : K.C.h + 1].copy()

    @property
    def command(self) -> np.ndarray:
        """``(B, 2)`` applied commands ``(v, w)`` after the limits."""
        return self.S[:, K.C.v : K.C.w + 1].copy()

    @property
    def steps(self) -> np.ndarray:
        """``(B,)`` steps since each env's reset."""
        return self.S[:, K.C.steps].astype(np.int64)

    @property
    def features(self) -> np.ndarray:
        """``(B, N, 2)`` float32 observed features (after latency, 0 where not visible)."""
        return self._block("feat", 2).astype(np.float32)

    @property
    def visible(self) -> np.ndarray:
        """``(B, N)`` int8: 1 where a feature is measured in the observation."""
        return self._block("vis", 1).astype(np.int8)

    @property
    def desired(self) -> np.ndarray:
        """``(B, N, 2)`` float32 desired image of each episode."""
        return self._block("des", 2).astype(np.float32)

    @property
    def in_fov(self) -> np.ndarray:
        """``(B, N)`` bool: in the field of view at the last measurement (before dropout)."""
        return self._block("fov", 1) != 0

    def pixels(self, features: np.ndarray, visible: np.ndarray) -> np.ndarray:
        """Pixel coordinates of normalized features, NaN where not visible (for rendering)."""
        uv = self.camera.to_pixels(features.astype(np.float64))
        uv[~np.asarray(visible, dtype=bool)] = np.nan
        return uv

    def errors(self) -> tuple[np.ndarray, np.ndarray]:
        """True position error (m) and wrapped heading error (rad) of every env."""
        x, y = self.S[:, K.C.x], self.S[:, K.C.y]
        return np.sqrt(x * x + y * y), wrap_angle(self.S[:, K.C.h])

    # ----------------------------------------------------------------- reset / step
    _OUTPUTS = ("of", "ob", "oi", "pose", "features", "visible", "desired")

    def _outputs(self, B: int | None = None) -> tuple[np.ndarray, ...]:
        B, N = (self.B if B is None else B), self.N
        scalars = (getattr(self, "_scalars", None) if B == self.B else None) or (
            np.empty((len(K.OUT_F), B)), np.empty((len(K.OUT_B), B), dtype=bool), np.empty((len(K.OUT_I), B), dtype=np.int64))
        return (*scalars, np.empty((B, 5)),
                np.empty((B, N, 2), dtype=np.float32), np.empty((B, N), dtype=np.int8),
                np.empty((B, N, 2), dtype=np.float32))

    def _publish(self, out: tuple[np.ndarray, ...]) -> dict[str, np.ndarray]:
        """The kernel's fresh output arrays by name (kept in :attr:`last`)."""
        self.last = dict(zip(self._OUTPUTS, out))
        return self.last

    def _check(self, code: int) -> None:
        if code == K.NO_SCENE:
            raise ValueError(
                f"random scene: no draw in {self.cfg.random_spec.max_tries} tries had all {self.N} points visible "
                "at the goal and at the start; widen the image or narrow RandomSceneSpec")

    def seed_envs(self, idx, rngs: list[np.random.Generator]) -> None:
        """Start a new stream in the envs ``idx``: env ``idx[k]`` draws its stream key from
        ``rngs[k]`` (its ``np_random``) and its episode count restarts at 0."""
        idx = np.asarray(idx, dtype=np.intp).reshape(-1)
        self.S[idx, K.C.stream0 : K.C.stream1 + 1] = np.array([draw_key(r) for r in rngs], dtype=np.float64).reshape(-1, 2)
        self.S[idx, K.C.episode] = 0.0

    def reset_envs(self, idx) -> dict[str, np.ndarray]:
        """Start the next episode of each env of ``idx`` (seed them first: :meth:`seed_envs`);
        returns the kernel's outputs (see :meth:`step`), every env's row, those of ``idx``
        fresh and the others as after the last call."""
        idx = np.asarray(idx, dtype=np.intp).reshape(-1)
        if self._randomize:
            self._draw(idx)
        out = self._outputs()
        if idx.size < self.B and self.last:
            for dst, key in zip(out, self._OUTPUTS):
                dst[...] = self.last[key]
        self._check(K.reset_batch(idx, self._rows(), self.S, *out))
        self.needs_reset[idx] = False
        return self._publish(out)

    def step_one(self, action) -> tuple:
        """:meth:`step` of a one-env simulator (``reuse_scalars=True``), by
        :func:`vservo_gym.sim.kernel.step_one`: returns ``(reward, terminated, is_success,
        failure, n_visible, time, effort, position_error, heading_error, reached, parked,
        time_to_reach, time_to_park)`` and the five reward terms (:data:`~vservo_gym.sim.params.REWARD_TERMS`) as Python scalars; the
        observation and ``pose`` arrays are in :attr:`last`, fresh."""
        if type(action) is np.ndarray and action.shape == (2,) and action.dtype.char in "fd":
            v, w = action.tolist()  # the fast path: float32/64 give Python floats (one numba signature)
        else:  # exact: a (2, 1) or (1, 2) array is refused, not reinterpreted
            v, w = as_actions(action, (2,), " = (v, w)").tolist()
        of, ob, oi = self._scalars or self._outputs()[:3]
        pose, feat, vis, des = np.empty((1, 5)), np.empty(self._obs_shape, np.float32), np.empty((1, self.N), np.int8), \
            np.empty(self._obs_shape, np.float32)
        args = (v, w, self.params, self.S, of, ob, oi, pose, feat, vis, des)
        if self._step_one is None:
            self._step_one = K.entry_point(K.step_one, args)
        code, *rest = self._step_one(*args)
        if code == K.BAD_ACTION:
            raise ValueError(f"action must be finite (v, w), got {[[v, w]]}")
        self.last = {"of": of, "ob": ob, "oi": oi, "pose": pose, "features": feat, "visible": vis, "desired": des}
        return rest

    def step(self, action: np.ndarray) -> dict[str, np.ndarray]:
        """Advance every env by ``dt`` with commands ``action`` ``(B, 2)`` (v, w); the envs
        flagged in ``needs_reset`` start their next episode instead (next-step autoreset),
        their action ignored and their reward 0.

        Out-of-range commands are clipped to the speed limits, then to what the
        acceleration limits allow.  Returns the kernel's fresh output arrays: ``of``
        (rows :data:`~vservo_gym.sim.kernel.OUT_F`), ``ob`` (``OUT_B``), ``oi`` (``OUT_I``),
        ``pose`` (B, 5: x, y, wrapped h, v, w) and the observation's ``features``,
        ``visible``, ``desired``; ``of`` ends with the reward's terms (``term_progress`` ...).
        """
        action = as_actions(action, (self.B, 2), ", one (v, w) row per env")
        if self._randomize and self.needs_reset.any():  # their next episode's draws
            self._draw(np.flatnonzero(self.needs_reset))
        out = self._outputs()
        code = K.step_batch(action, self.needs_reset, self._rows(), self.S, *out, chooser=self.threads)
        if code == K.BAD_ACTION:
            raise ValueError(f"action must be finite (v, w), got {action.tolist()}")
        self._check(code)
        return self._publish(out)
