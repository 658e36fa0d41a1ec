"""The simulator shared by :class:`ParkingEnv` and :class:`ParkingVectorEnv`.

:class:`ParkingConfig` is every parameter, validated; :class:`ParkingSim` holds the state
of ``B`` robots (``B = 1`` for the single env) in a few arrays and advances them with the
compiled kernel of :mod:`vservo_gym.sim.kernel` (its docstring states the measurement model).
Both envs call the same kernel, so their physics, measurement and reward are one code
(the layout of gymnax: one pure per-env step over frozen parameters, batched by a loop).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from vservo_gym.sim import kernel as K
from vservo_gym.vision.camera import CameraIntrinsics
from vservo_gym.sim.kinematics import RobotLimits
from vservo_gym.sim.noise import draw_key
from vservo_gym.sim.scenes import PAPER_CAMERA, RandomSceneSpec, Scene, make_scene

__all__ = ["ParkingConfig", "ParkingSim", "wrap_angle", "FAILURE_NAMES"]

FAILURE_NAMES = ("none", "features_lost", "collision")


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class ParkingConfig:
    """Every parameter of the simulation, checked on construction (``ValueError`` names
    the parameter and its allowed range).  See the env docstring for their meaning."""

    scene: str | Scene = "paper"
    n_features: int = 4
    random_spec: RandomSceneSpec = field(default_factory=RandomSceneSpec)
    camera: CameraIntrinsics | None = None
    noise_px: float = 0.3
    desired_noise_px: float | None = None
    dropout: float = 0.0
    latency_steps: int = 0
    dt: float = 0.1
    limits: RobotLimits = field(default_factory=RobotLimits)
    camera_offset: float = 0.0
    min_depth: float = 0.2
    position_tol: float = 0.05
    heading_tol: float = float(np.deg2rad(2.0))
    terminate_on_success: bool = True
    min_visible: int = 2
    lost_steps: int = 10
    min_distance: float = 0.2
    reward_mode: str = "dense"
    heading_weight: float = 0.5
    effort_weight: float = 0.05
    visibility_weight: float = 0.5
    success_bonus: float = 10.0
    failure_penalty: float = 10.0

    def __post_init__(self) -> None:
        def need(ok: bool, name: str, rng: str) -> None:
            if not ok:
                raise ValueError(f"{name} must be {rng}, got {getattr(self, name)!r}")

        finite = lambda name: np.isfinite(getattr(self, name))  # noqa: E731
        need(finite("noise_px") and self.noise_px >= 0, "noise_px", ">= 0 (pixels)")
        if self.desired_noise_px is not None:
            need(finite("desired_noise_px") and self.desired_noise_px >= 0, "desired_noise_px", ">= 0 (pixels) or None")
        need(finite("dropout") and 0 <= self.dropout <= 1, "dropout", "in [0, 1]")
        need(self.latency_steps in (0, 1), "latency_steps", "0 or 1")
        need(finite("dt") and self.dt > 0, "dt", "> 0 (seconds)")
        need(finite("camera_offset"), "camera_offset", "finite (metres)")
        need(finite("min_depth") and self.min_depth > 0, "min_depth", "> 0 (metres)")
        need(finite("position_tol") and self.position_tol > 0, "position_tol", "> 0 (metres)")
        need(finite("heading_tol") and self.heading_tol > 0, "heading_tol", "> 0 (radians)")
        need(self.min_visible >= 0, "min_visible", ">= 0")
        need(self.lost_steps >= 1, "lost_steps", ">= 1")
        need(finite("min_distance") and self.min_distance >= 0, "min_distance", ">= 0 (metres)")
        need(self.reward_mode in ("dense", "sparse"), "reward_mode", "'dense' or 'sparse'")
        need(self.n_features >= 2, "n_features", ">= 2")
        for name in ("heading_weight", "effort_weight", "visibility_weight", "success_bonus", "failure_penalty"):
            need(finite(name) and getattr(self, name) >= 0, name, ">= 0")
        if not isinstance(self.limits, RobotLimits):
            raise ValueError(f"limits must be a RobotLimits, got {type(self.limits).__name__}")
        if self.camera is not None and not isinstance(self.camera, CameraIntrinsics):
            raise ValueError(f"camera must be a CameraIntrinsics or None, got {type(self.camera).__name__}")
        if not isinstance(self.random_spec, RandomSceneSpec):
            raise ValueError(f"random_spec must be a RandomSceneSpec, got {type(self.random_spec).__name__}")
        self.fixed_scene()  # raises on an unknown name or a bad scene

    @classmethod
    def from_kwargs(cls, **kwargs) -> "ParkingConfig":
        """Build from env keyword arguments; ``v_max``, ``w_max``, ``a_v_max``, ``a_w_max``
        go to :class:`RobotLimits`; unknown names raise ``TypeError`` listing the valid ones."""
        lim = {k: kwargs.pop(k) for k in ("v_max", "w_max", "a_v_max", "a_w_max") if k in kwargs}
        if lim:
            kwargs["limits"] = RobotLimits(**{**RobotLimits().__dict__, **lim})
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
        return make_scene(self.scene, **({"camera": self.camera} if self.camera is not None else {}))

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


class ParkingSim:
    """State of ``num_envs`` robots, advanced by :mod:`vservo_gym.sim.kernel`.

    The state is one float64 row per env (:data:`vservo_gym.sim.kernel.STATE_COLUMNS`, then the
    points, the last measurement, the desired image and the latency buffer); the
    properties below are copies of its parts.

    Randomness: seeding an env draws one stream key from its generator (its
    ``np_random``); each episode's random scene, start jitter and measurement noise are
    then counter-based functions of the stream key and the episode count
    (:mod:`vservo_gym.sim.noise`), so the result for an env does not depend on the batch it is
    in.

    ``max_episode_steps`` (vector env only) makes the kernel report truncation.  With
    ``reuse_scalars`` the float, bool and int outputs (``of``, ``ob``, ``oi``) are
    overwritten at every call instead of fresh (the single env turns them into Python
    scalars at once).  Assigning ``cfg`` (domain randomization, curricula) takes effect at
    the next reset or step; the scene kind, camera and number of features must stay the same.
    """

    def __init__(self, config: ParkingConfig, num_envs: int = 1, max_episode_steps: int | None = None,
                 reuse_scalars: bool = False) -> None:
        self.B = B = int(num_envs)
        self._max_steps = max_episode_steps
        self.camera = config.effective_camera
        self.N = N = config.num_features
        self.low, self.high = self.camera.normalized_bounds()
        self.S = np.zeros((B, K.state_width(N)))
        self._cols = dict(zip(("pts", "feat", "vis", "des", "fov"), K.layout(N)[:5]))
        self.needs_reset = np.zeros(B, dtype=bool)
        self.last: dict[str, np.ndarray] = {}
        self._cfg = None
        self.cfg = config
        self._scalars = self._outputs()[:3] if reuse_scalars else None
        self._obs_shape = (B, N, 2)

    @property
    def cfg(self) -> ParkingConfig:
        return self._cfg

    @cfg.setter
    def cfg(self, config: ParkingConfig) -> None:
        if self._cfg is not None and (config.num_features != self.N or config.effective_camera != self.camera or (
                (config.scene == "random") != (self._cfg.scene == "random"))):
            raise ValueError("a new cfg must keep the scene kind, the camera and the number of features")
        self._cfg = config
        self._fixed_scene = config.fixed_scene()
        if self._fixed_scene is not None:
            self._block("pts", 3)[:] = self._fixed_scene.points
        self.params = K.pack_params(config, self.camera, self._fixed_scene, self._max_steps)

    # ----------------------------------------------------------------- views
    def _block(self, name: str, width: int) -> np.ndarray:
        o = self._cols[name]
        return self.S[:, o : o + width * self.N].reshape(self.B, self.N, width) if width > 1 else self.S[:, o : o + self.N]

    @property
    def points(self) -> np.ndarray:
        """``(B, N, 3)`` feature points of each env's episode in ``F*``."""
        return self._block("pts", 3).copy()

    @property
    def pose(self) -> np.ndarray:
        """``(B, 3)`` camera poses ``(x, y, h)`` in ``F*``, h not wrapped."""
        return self.S[:, K.X : K.H + 1].copy()

    @property
    def command(self) -> np.ndarray:
        """``(B, 2)`` applied commands ``(v, w)`` after the limits."""
        return self.S[:, K.V : K.W + 1].copy()

    @property
    def steps(self) -> np.ndarray:
        """``(B,)`` steps since each env's reset."""
        return self.S[:, K.STEPS].astype(np.int64)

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
        x, y = self.S[:, K.X], self.S[:, K.Y]
        return np.sqrt(x * x + y * y), wrap_angle(self.S[:, K.H])

    # ----------------------------------------------------------------- reset / step
    _OUTPUTS = ("of", "ob", "oi", "pose", "features", "visible", "desired")

    def _outputs(self) -> tuple[np.ndarray, ...]:
        B, N = self.B, self.N
        scalars = getattr(self, "_scalars", None) or (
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
        self.S[idx, K.S0 : K.S1 + 1] = np.array([draw_key(r) for r in rngs], dtype=np.float64).reshape(-1, 2)
        self.S[idx, K.EPISODE] = 0.0

    def reset_envs(self, idx) -> dict[str, np.ndarray]:
        """Start the next episode of each env of ``idx`` (seed them first: :meth:`seed_envs`);
        returns the kernel's outputs (see :meth:`step`), every env's row, those of ``idx``
        fresh and the others as after the last call."""
        idx = np.asarray(idx, dtype=np.intp).reshape(-1)
        out = self._outputs()
        if idx.size < self.B and self.last:
            for dst, key in zip(out, self._OUTPUTS):
                dst[...] = self.last[key]
        self._check(K.reset_batch(idx, self.params, self.S, *out))
        self.needs_reset[idx] = False
        return self._publish(out)

    def step_one(self, action) -> tuple:
        """:meth:`step` of a one-env simulator (``reuse_scalars=True``), by
        :func:`vservo_gym.sim.kernel.step_one`: returns ``(reward, terminated, is_success,
        failure, n_visible, time, effort, position_error, heading_error)`` as Python
        scalars; the observation and ``pose`` arrays are in :attr:`last`, fresh."""
        if type(action) is np.ndarray and action.shape == (2,):
            v, w = action.tolist()
        else:
            a = np.asarray(action, dtype=np.float64)
            if a.shape != (2,):  # exact: a (2, 1) or (1, 2) array is refused, not reinterpreted
                raise ValueError(f"action must have shape (2,) = (v, w), got shape {a.shape}")
            v, w = a.tolist()
        of, ob, oi = self._scalars or self._outputs()[:3]
        pose, feat, vis, des = np.empty((1, 5)), np.empty(self._obs_shape, np.float32), np.empty((1, self.N), np.int8), \
            np.empty(self._obs_shape, np.float32)
        code, *rest = K.step_one(v, w, self.params, self.S, of, ob, oi, pose, feat, vis, des)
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
        ``visible``, ``desired``.
        """
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.B, 2):  # exact: (2, B) would silently swap v and w across envs
            raise ValueError(f"action must have shape ({self.B}, 2), one (v, w) row per env, got shape {action.shape}")
        out = self._outputs()
        code = K.step_batch(action, self.needs_reset, self.params, self.S, *out)
        if code == K.BAD_ACTION:
            raise ValueError(f"action must be finite (v, w), got {action.tolist()}")
        self._check(code)
        return self._publish(out)
