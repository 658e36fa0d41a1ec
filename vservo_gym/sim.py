"""The batched simulator shared by :class:`ParkingEnv` and :class:`ParkingVectorEnv`.

One :class:`ParkingSim` holds the state of ``B`` robots (``B = 1`` for the single env):
camera poses in ``F*``, applied commands, step counters, the measurement keys of
:mod:`vservo_gym.noise` and the last observation.  Both envs call the same methods, so their
physics, measurement and reward are the same code (the layout of Gymnasium's CartPole
and its ``CartPoleVectorEnv``).

Measurement model (Sec. II and VI): the points of the scene are projected with Eq. (3);
a point is *in the field of view* when it lies in front of the camera (X > ``min_depth``)
and inside the image less ``camera.margin_px``; Gaussian noise of ``noise_px`` pixels is
added to ``(u, v)`` (to the desired image too: ``desired_noise_px``, default the same);
each visible point is then dropped with probability ``dropout``;
with ``latency_steps = 1`` the observation is that of the previous frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from . import noise
from .camera import CameraIntrinsics
from .kinematics import RobotLimits, integrate_arc, limit_command
from .scenes import PAPER_CAMERA, RandomSceneSpec, Scene, make_scene, sample_random_points

__all__ = ["ParkingConfig", "ParkingSim", "wrap_angle", "FAILURE_NAMES"]

FAILURE_NAMES = ("none", "features_lost", "collision")
# Counters reserved for the episode's one-off draws (steps count from 0 far below them).
_DESIRED_COUNTER = np.uint32(0xFFFFFFFF)  # noise of the desired image
_JITTER_COUNTER = np.uint32(0xFFFFFFFE)  # start jitter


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
    """State and physics of ``num_envs`` robots; see the module docstring.

    Randomness: a reset draws one key per env from that env's generator (its
    ``np_random``); the random scene, the start jitter and all measurement noise are then
    counter-based functions of the key (:mod:`vservo_gym.noise`), so that envs being
    reset or stepped are processed together in numpy and the result for an env does not
    depend on the batch it is in.  The points are held as contiguous ``(B, N)``
    coordinate arrays and the noise trigonometry runs in float32, for speed.
    """

    def __init__(self, config: ParkingConfig, num_envs: int = 1) -> None:
        self.cfg = config
        self.B = B = int(num_envs)
        self.camera = cam = config.effective_camera
        self.N = N = config.num_features
        self._fixed_scene = config.fixed_scene()
        self.low, self.high = cam.normalized_bounds()
        self._Px, self._Py, self._Pz = (np.zeros((B, N)) for _ in range(3))
        if self._fixed_scene is not None:
            for k, arr in enumerate((self._Px, self._Py, self._Pz)):
                arr[:] = self._fixed_scene.points[:, k]
        self.pose = np.zeros((B, 3))
        self.command = np.zeros((B, 2))
        self.steps = np.zeros(B, dtype=np.int64)
        self.lost = np.zeros(B, dtype=np.int64)
        self.key = np.zeros((B, 2), dtype=np.uint32)
        self.potential = np.zeros(B)
        self.desired = np.zeros((B, N, 2), dtype=np.float32)
        self.features = np.zeros((B, N, 2), dtype=np.float32)  # observed (after latency)
        self.visible = np.zeros((B, N), dtype=bool)
        self.in_fov = np.zeros((B, N), dtype=bool)
        self._pending = (np.zeros((B, N, 2), dtype=np.float32), np.zeros((B, N), dtype=bool))
        self._nearest_x = np.zeros(B)  # x* of the nearest feature: beyond it = collision
        mu, mv = cam.margin_px
        self._box = ((cam.u0 - mu) / cam.fu, (cam.u0 - cam.width + mu) / cam.fu,
                     (cam.v0 - mv) / cam.fv, (cam.v0 - cam.height + mv) / cam.fv)  # y_hi, y_lo, z_hi, z_lo

    # ----------------------------------------------------------------- views
    @property
    def points(self) -> np.ndarray:
        """``(B, N, 3)`` feature points of each env's episode in ``F*`` (a copy)."""
        return np.stack([self._Px, self._Py, self._Pz], axis=-1)

    def pixels(self, features: np.ndarray, visible: np.ndarray) -> np.ndarray:
        """Pixel coordinates of normalized features, NaN where not visible (for rendering)."""
        uv = self.camera.to_pixels(features.astype(np.float64))
        uv[~visible] = np.nan
        return uv

    # ----------------------------------------------------------------- measurement
    def _measure(self, idx, pose: np.ndarray, counter: np.ndarray, with_dropout: bool = True, sigma: float | None = None):
        """Measure the envs ``idx`` (a slice or an index array) from ``pose`` (n, 3) with
        pixel noise ``sigma`` (default ``noise_px``): float32 features ``(n, N, 2)`` (0
        where not visible), visibility, field of view."""
        cam, cfg, N = self.camera, self.cfg, self.N
        sigma = cfg.noise_px if sigma is None else sigma
        h = pose[:, 2:3]
        c, s = np.cos(h), np.sin(h)
        dx = self._Px[idx] - pose[:, 0:1]
        dy = self._Py[idx] - pose[:, 1:2]
        X = c * dx + s * dy
        Y = c * dy - s * dx
        in_front = X > cfg.min_depth
        inv = 1.0 / np.where(in_front, X, 1.0)
        y = Y * inv  # Eq. (4)
        z = self._Pz[idx] * inv
        y_hi, y_lo, z_hi, z_lo = self._box
        in_fov = in_front & (y <= y_hi) & (y >= y_lo) & (z <= z_hi) & (z >= z_lo)
        drop = with_dropout and cfg.dropout > 0
        if sigma > 0 or drop:
            rnd = noise.uniform32(self.key[idx], counter, 3 * N)
        if sigma > 0:  # Box-Muller pixel noise, mapped to normalized units by Eq. (5)
            r = np.log(rnd[:, :N])
            r *= np.float32(-2.0)
            np.sqrt(r, out=r)
            a = rnd[:, N : 2 * N]
            a *= np.float32(2.0 * np.pi)
            y -= r * np.cos(a) * (sigma / cam.fu)
            z -= r * np.sin(a) * (sigma / cam.fv)
        visible = in_fov & (rnd[:, 2 * N :] >= cfg.dropout) if drop else in_fov
        feats = np.empty(y.shape + (2,), dtype=np.float32)
        feats[..., 0] = np.clip(y, self.low[0], self.high[0])
        feats[..., 1] = np.clip(z, self.low[1], self.high[1])
        feats *= visible[..., None]
        return feats, visible, in_fov, dx, dy

    def _observe(self, idx, fresh: bool) -> tuple[np.ndarray, np.ndarray]:
        feats, vis, fov, dx, dy = self._measure(idx, self.pose[idx], self.steps[idx].astype(np.uint32))
        self.in_fov[idx] = fov
        if self.cfg.latency_steps:
            if not fresh:
                self.features[idx], self.visible[idx] = self._pending[0][idx], self._pending[1][idx]
            self._pending[0][idx], self._pending[1][idx] = feats, vis
        if fresh or not self.cfg.latency_steps:
            self.features[idx], self.visible[idx] = feats, vis
        return dx, dy

    # ----------------------------------------------------------------- errors
    def errors(self) -> tuple[np.ndarray, np.ndarray]:
        """True position error (m) and wrapped heading error (rad) of every env."""
        x, y = self.pose[:, 0], self.pose[:, 1]
        return np.sqrt(x * x + y * y), wrap_angle(self.pose[:, 2])

    def _potential(self, pos_err: np.ndarray, head_err: np.ndarray) -> np.ndarray:
        return pos_err + self.cfg.heading_weight * np.abs(head_err)

    # ----------------------------------------------------------------- reset / step
    def reset_env(self, i: int, rng: np.random.Generator) -> None:
        """Start episode ``i`` with randomness from ``rng`` (that env's ``np_random``)."""
        self.reset_envs(np.array([i]), [rng])

    def reset_envs(self, idx: np.ndarray, rngs: list[np.random.Generator]) -> None:
        """Start new episodes in the envs ``idx``, env ``idx[k]`` drawing its key from
        ``rngs[k]``; the scene (``random`` only), the start jitter and the noise of the
        desired image (measured at the goal, no dropout) follow from the key."""
        cfg = self.cfg
        idx = np.asarray(idx, dtype=np.intp)
        keys = np.stack([noise.draw_key(rng) for rng in rngs]) if len(rngs) else np.zeros((0, 2), np.uint32)
        self.key[idx] = keys
        scene = self._fixed_scene
        if scene is None:
            pts, start = sample_random_points(keys, cfg.n_features, cfg.random_spec, self.camera, cfg.min_depth)
            self._Px[idx], self._Py[idx], self._Pz[idx] = pts[..., 0], pts[..., 1], pts[..., 2]
            self.pose[idx] = start
        else:
            jitter = np.asarray(scene.start_jitter)
            self.pose[idx] = scene.start_pose
            if jitter.any():
                u = noise.uniform(keys, np.full(idx.size, _JITTER_COUNTER), 3)
                self.pose[idx] += (2.0 * u - 1.0) * jitter
        self.command[idx] = 0.0
        self.steps[idx] = 0
        self.lost[idx] = 0
        self._nearest_x[idx] = self._Px[idx].min(axis=1)
        goal = np.zeros((idx.size, 3))
        counter = np.full(idx.size, _DESIRED_COUNTER)
        self.desired[idx] = self._measure(idx, goal, counter, with_dropout=False, sigma=cfg.desired_sigma)[0]
        self._observe(idx, fresh=True)
        pos, head = self.errors()
        self.potential[idx] = self._potential(pos[idx], head[idx])

    def step(self, action: np.ndarray) -> dict[str, np.ndarray]:
        """Advance all envs by ``dt`` with commands ``action`` ``(B, 2)`` (v, w).

        Out-of-range commands are clipped to the speed limits, then to what the
        acceleration limits allow.  Returns per-env arrays: ``reward``, ``terminated``,
        ``is_success``, ``failure`` (index into :data:`FAILURE_NAMES`), ``effort``,
        ``position_error``, ``heading_error``.
        """
        cfg = self.cfg
        action = np.asarray(action, dtype=np.float64)
        if action.size != 2 * self.B:
            raise ValueError(f"action must have shape ({self.B}, 2) (v, w) per env, got shape {action.shape}")
        action = action.reshape(self.B, 2)
        if not np.isfinite(action).all():
            raise ValueError(f"action must be finite (v, w), got {action.tolist()}")
        cmd = limit_command(action, self.command, cfg.limits, cfg.dt)
        self.command = cmd
        self.pose = integrate_arc(self.pose, cmd[:, 0], cmd[:, 1], cfg.dt, cfg.camera_offset)
        self.steps += 1
        dx, dy = self._observe(slice(None), fresh=False)

        pos_err, head_err = self.errors()
        success = (pos_err <= cfg.position_tol) & (np.abs(head_err) <= cfg.heading_tol)
        n_fov = np.count_nonzero(self.in_fov, axis=1)
        self.lost = np.where(n_fov < cfg.min_visible, self.lost + 1, 0)
        dx *= dx
        dy *= dy
        dx += dy
        collided = (dx.min(axis=1) < cfg.min_distance**2) | (self.pose[:, 0] >= self._nearest_x)
        failure = np.where(self.lost >= cfg.lost_steps, 1, 2 * collided)
        failed = failure > 0
        terminated = failed | success if cfg.terminate_on_success else failed

        vw = cmd / np.array([cfg.limits.v_max, cfg.limits.w_max])
        vw *= vw
        effort = vw[:, 0] + vw[:, 1]
        if cfg.reward_mode == "dense":
            potential = self._potential(pos_err, head_err)
            reward = (self.potential - potential) - cfg.dt * (
                cfg.effort_weight * effort + cfg.visibility_weight * (1.0 - n_fov / self.N)
            )
            self.potential = potential
        else:
            reward = success - 1.0
        reward += cfg.success_bonus * success - cfg.failure_penalty * failed
        return {
            "reward": reward,
            "terminated": terminated,
            "is_success": success,
            "failure": failure,
            "effort": effort,
            "position_error": pos_err,
            "heading_error": head_err,
        }
