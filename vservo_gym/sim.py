"""The batched simulator shared by :class:`ParkingEnv` and :class:`ParkingVectorEnv`.

One :class:`ParkingSim` holds the state of ``B`` robots (``B = 1`` for the single env):
camera poses in ``F*``, applied commands, step counters, the measurement keys of
:mod:`vservo_gym.noise` and the last observation.  Both envs call the same methods, so their
physics, measurement and reward are the same code (the layout of Gymnasium's CartPole
and its ``CartPoleVectorEnv``).

Measurement model (Sec. II and VI): the points of the scene are projected with Eq. (3);
a point is *in the field of view* when it lies in front of the camera (X > ``min_depth``)
and inside the image less ``camera.margin_px``; Gaussian noise of ``noise_px`` pixels is
added to ``(u, v)``; each visible point is then dropped with probability ``dropout``;
with ``latency_steps = 1`` the observation is that of the previous frame.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from . import noise
from .camera import CameraIntrinsics, in_field_of_view, normalize, points_in_camera
from .kinematics import RobotLimits, integrate_arc, limit_command
from .scenes import PAPER_CAMERA, RandomSceneSpec, Scene, make_scene, sample_random_scene

__all__ = ["ParkingConfig", "ParkingSim", "wrap_angle", "FAILURE_NAMES"]

FAILURE_NAMES = ("none", "features_lost", "collision")
_DESIRED_COUNTER = np.uint32(0xFFFFFFFF)  # reserved counter for the desired image's noise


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

    def fixed_scene(self) -> Scene | None:
        """The scene with ``camera`` applied, or ``None`` for ``random`` (drawn per episode)."""
        if self.scene == "random":
            return None
        return make_scene(self.scene, **({"camera": self.camera} if self.camera is not None else {}))

    @property
    def effective_camera(self) -> CameraIntrinsics:
        if self.camera is not None:
            return self.camera
        return PAPER_CAMERA if self.scene == "random" else make_scene(self.scene).camera

    @property
    def num_features(self) -> int:
        return self.n_features if self.scene == "random" else make_scene(self.scene).n_features


class ParkingSim:
    """State and physics of ``num_envs`` robots; see the module docstring."""

    def __init__(self, config: ParkingConfig, num_envs: int = 1) -> None:
        self.cfg = config
        self.B = int(num_envs)
        self.camera = config.effective_camera
        self.N = config.num_features
        self._fixed_scene = config.fixed_scene()
        self.low, self.high = self.camera.normalized_bounds()
        B, N = self.B, self.N
        self.points = np.zeros((B, N, 3))
        if self._fixed_scene is not None:
            self.points[:] = self._fixed_scene.points
        self.pose = np.zeros((B, 3))
        self.command = np.zeros((B, 2))
        self.steps = np.zeros(B, dtype=np.int64)
        self.lost = np.zeros(B, dtype=np.int64)
        self.key = np.zeros((B, 2), dtype=np.uint32)
        self.potential = np.zeros(B)
        self.desired = np.zeros((B, N, 2))
        self.desired_uv = np.zeros((B, N, 2))
        self.features = np.zeros((B, N, 2))  # observed (after latency)
        self.visible = np.zeros((B, N), dtype=bool)
        self.uv = np.zeros((B, N, 2))  # observed pixels, for rendering
        self._pending = (np.zeros((B, N, 2)), np.zeros((B, N), dtype=bool), np.zeros((B, N, 2)))
        self.in_fov = np.zeros((B, N), dtype=bool)

    # ----------------------------------------------------------------- measurement
    def _measure(self, idx: np.ndarray | slice, counter: np.ndarray, with_dropout: bool = True):
        cam, cfg = self.camera, self.cfg
        m, X = normalize(points_in_camera(self.points[idx], self.pose[idx]))
        uv = cam.to_pixels(m)
        in_fov = in_field_of_view(uv, X, cam, cfg.min_depth)
        n = in_fov.shape[0]
        need_u = (cfg.noise_px > 0) or (with_dropout and cfg.dropout > 0)
        if need_u:
            u = noise.uniform(self.key[idx], counter, 3 * self.N)
        if cfg.noise_px > 0:
            N = self.N
            r = np.sqrt(-2.0 * np.log(u[:, :N])) * cfg.noise_px
            a = (2.0 * np.pi) * u[:, N : 2 * N]
            uv = uv + np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
        visible = in_fov
        if with_dropout and cfg.dropout > 0:
            visible = in_fov & (u[:, 2 * self.N :] >= cfg.dropout)
        feats = np.clip(cam.to_normalized(uv), self.low, self.high)
        feats[~visible] = 0.0
        uv[~visible] = np.nan
        return feats.reshape(n, self.N, 2), visible, uv, in_fov

    def _observe(self, idx, fresh: bool) -> None:
        feats, vis, uv, fov = self._measure(idx, self.steps[idx].astype(np.uint32))
        self.in_fov[idx] = fov
        if self.cfg.latency_steps and not fresh:
            self.features[idx], self.visible[idx], self.uv[idx] = (p[idx] for p in self._pending)
        else:
            self.features[idx], self.visible[idx], self.uv[idx] = feats, vis, uv
        for buf, val in zip(self._pending, (feats, vis, uv)):
            buf[idx] = val

    # ----------------------------------------------------------------- errors
    def errors(self) -> tuple[np.ndarray, np.ndarray]:
        """True position error (m) and wrapped heading error (rad) of every env."""
        return np.hypot(self.pose[:, 0], self.pose[:, 1]), wrap_angle(self.pose[:, 2])

    def _potential(self, pos_err: np.ndarray, head_err: np.ndarray) -> np.ndarray:
        return pos_err + self.cfg.heading_weight * np.abs(head_err)

    # ----------------------------------------------------------------- reset / step
    def reset_env(self, i: int, rng: np.random.Generator) -> None:
        """Start episode ``i`` with randomness from ``rng`` (that env's ``np_random``)."""
        cfg = self.cfg
        if self._fixed_scene is None:
            scene = sample_random_scene(rng, cfg.n_features, cfg.random_spec, self.camera, cfg.min_depth)
        else:
            scene = self._fixed_scene
        jitter = np.asarray(scene.start_jitter)
        start = scene.start_pose + (rng.uniform(-jitter, jitter) if jitter.any() else 0.0)
        self.points[i] = scene.points
        self.pose[i] = start
        self.command[i] = 0.0
        self.steps[i] = 0
        self.lost[i] = 0
        self.key[i] = noise.draw_key(rng)
        sl = slice(i, i + 1)
        saved = self.pose[i].copy()
        self.pose[i] = 0.0  # the desired image: measured once at the goal, noise but no dropout
        feats, _, uv, _ = self._measure(sl, np.array([_DESIRED_COUNTER]), with_dropout=False)
        self.desired[i], self.desired_uv[i] = feats[0], uv[0]
        self.pose[i] = saved
        self._observe(sl, fresh=True)
        self.potential[i] = self._potential(*(e[i] for e in self.errors()))

    def step(self, action: np.ndarray) -> dict[str, np.ndarray]:
        """Advance all envs by ``dt`` with commands ``action`` ``(B, 2)`` (v, w).

        Out-of-range commands are clipped to the speed limits, then to what the
        acceleration limits allow.  Returns per-env arrays: ``reward``, ``terminated``,
        ``is_success``, ``failure`` (index into :data:`FAILURE_NAMES`), ``effort``.
        """
        cfg = self.cfg
        action = np.asarray(action, dtype=np.float64).reshape(self.B, 2)
        if not np.isfinite(action).all():
            raise ValueError(f"action must be finite (v, w), got {action.tolist()}")
        cmd = limit_command(action, self.command, cfg.limits, cfg.dt)
        self.command = cmd
        self.pose = integrate_arc(self.pose, cmd[:, 0], cmd[:, 1], cfg.dt, cfg.camera_offset)
        self.steps += 1
        self._observe(slice(None), fresh=False)

        pos_err, head_err = self.errors()
        success = (pos_err <= cfg.position_tol) & (np.abs(head_err) <= cfg.heading_tol)
        n_fov = self.in_fov.sum(axis=1)
        self.lost = np.where(n_fov < cfg.min_visible, self.lost + 1, 0)
        rel = self.points[:, :, :2] - self.pose[:, None, :2]
        too_close = (np.hypot(rel[..., 0], rel[..., 1]) < cfg.min_distance).any(axis=1)
        passed = self.pose[:, 0] >= self.points[:, :, 0].min(axis=1)
        failure = np.where(self.lost >= cfg.lost_steps, 1, np.where(too_close | passed, 2, 0))
        terminated = (failure > 0) | (success & cfg.terminate_on_success)

        lim = cfg.limits
        effort = (cmd[:, 0] / lim.v_max) ** 2 + (cmd[:, 1] / lim.w_max) ** 2
        if cfg.reward_mode == "dense":
            potential = self._potential(pos_err, head_err)
            reward = (self.potential - potential) - cfg.dt * (
                cfg.effort_weight * effort + cfg.visibility_weight * (1.0 - n_fov / self.N)
            )
            self.potential = potential
        else:
            reward = success.astype(np.float64) - 1.0
        reward = reward + cfg.success_bonus * success - cfg.failure_penalty * (failure > 0)
        return {
            "reward": reward,
            "terminated": terminated,
            "is_success": success,
            "failure": failure,
            "effort": effort,
            "position_error": pos_err,
            "heading_error": head_err,
        }
