"""Shared pieces of the reference policies: batch bookkeeping, the estimator adapter, the
controlled-point choice and the known-structure refit.

Used by :mod:`vservo_gym.policies` (:class:`~vservo_gym.policies.AnalyticPolicy`) and
:mod:`vservo_gym.policies.pbvs` (:class:`~vservo_gym.policies.pbvs.OraclePolicy`,
:class:`~vservo_gym.policies.pbvs.PolarPBVSPolicy`); everything public here is re-exported by
:mod:`vservo_gym.policies`.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping

import numpy as np

from vservo_gym.sim.kinematics import RobotLimits

__all__ = ["BatchEstimate", "select_point", "refine_known_structure", "EnvParts", "env_parts"]


#: estimator statuses whose theta is trusted
_GOOD = ("ok", "two_point")



FEATURE_KEYS = ("desired", "features", "visible")


def require_feature_keys(obs: Mapping[str, Any], who: str) -> None:
    """One line naming both sides when ``obs`` lacks a key of the feature observation
    (e.g. ``observation="image"``), instead of a bare ``KeyError``."""
    missing = [k for k in FEATURE_KEYS if k not in obs]
    if missing:
        raise ValueError(f"{who} reads the observation keys {list(FEATURE_KEYS)}; missing {missing} in the keys given "
                         f"{sorted(map(str, obs))} (it needs the feature observation)")

class BatchEstimate:
    """Batched view of the estimator's output: ``theta`` ``(B,)``, ``t_scaled`` ``(B, 2)``,
    ``ref_index`` ``(B,)``, ``depth_ratios`` ``(B, N)`` (``X_ref*/X_j*``, NaN if unknown),
    ``ok`` ``(B,)`` (status in ``ok``/``two_point``)."""

    def __init__(self, raw: Any, B: int, N: int) -> None:
        items = raw if isinstance(raw, (list, tuple)) else None
        get = (lambda name, default: np.array([getattr(r, name, default) for r in items], dtype=object)) \
            if items is not None else (lambda name, default: getattr(raw, name, default))
        self.theta = _float(get("theta", np.nan), (B,))
        self.t_scaled = _float(get("t_scaled", np.nan), (B, 2))
        self.ref_index = np.asarray(_float(get("ref_index", 0), (B,)), dtype=float)
        dr = get("depth_ratios", None)
        if dr is None or (items is not None and any(d is None for d in dr)):
            self.depth_ratios = np.full((B, N), np.nan)
            self.depth_ratios[np.arange(B), np.nan_to_num(self.ref_index).astype(int)] = 1.0
        else:
            d = _float(dr, (B, N))
            self.depth_ratios = np.where(d > 0, d, np.nan)  # the estimator reports 0 = not estimated
        status = np.broadcast_to(np.asarray(get("status", "ok"), dtype=object).reshape(-1), (B,))
        # names ("ok", ...) or the batch estimator's int codes (0 = ok, 1 = two_point)
        self.ok = np.array([s in _GOOD if isinstance(s, str) else int(s) in (0, 1) for s in status])
        self.ok &= np.isfinite(self.theta)


def _float(val: Any, shape: tuple[int, ...]) -> np.ndarray:
    if isinstance(val, np.ndarray) and val.dtype == object:
        val = np.stack([np.asarray(v, dtype=float) for v in val])
    return np.broadcast_to(np.asarray(val, dtype=float), shape).astype(float)


def _default_estimator(m: np.ndarray, m_star: np.ndarray, visible: np.ndarray, prev_theta: np.ndarray) -> Any:
    from vservo_gym.vision import estimation  # imported lazily: it is heavy and optional for the oracle

    return estimation.estimate_motion_batch(m, m_star, visible, prev_theta)


def select_point(yz: np.ndarray, yz_star: np.ndarray, visible: np.ndarray) -> int:
    """Controlled point ``i``: visible now and in the desired image, with the largest
    ``min(|z_i|, |z_i*|)`` -- ``rho = (y/z, 1/z)`` of Eq. (34) is best conditioned, and a
    large ``|z|`` keeps ``|v| ~ |k1| X/|Z|`` moderate (Eq. (57)).  Falls back to the desired
    image alone when no point qualifies.

    >>> select_point(np.array([[0.1, -0.05], [0.0, -0.2]]), np.array([[0.1, -0.1], [0.0, -0.3]]), np.array([1, 1]))
    1
    """
    z, zs = np.abs(yz[:, 1]), np.abs(yz_star[:, 1])
    seen_star = np.any(yz_star != 0, axis=1)
    score = np.where((np.asarray(visible) > 0) & seen_star, np.minimum(z, zs), -1.0)
    if score.max() <= 0:
        score = np.where(seen_star, zs, -1.0)
    return int(np.argmax(score))


@dataclasses.dataclass(frozen=True)
class EnvParts:
    """What a policy's ``from_env`` reads of an env: ``dt`` (s), the single env's action space,
    the robot's :class:`~vservo_gym.sim.kinematics.RobotLimits`, the camera (or one per env) and
    ``min_depth`` (m); for the oracles, ``pose_fn`` / ``points_fn`` returning the true poses
    ``(B, 3)`` and points ``(B, N, 3)`` (None: read from the env itself).  :func:`env_parts`
    builds it from a Gymnasium env; a batch of other envs builds its own (``vservo-gym compare``)."""

    dt: float
    action_space: Any
    limits: RobotLimits = dataclasses.field(default_factory=RobotLimits)
    camera: Any = None
    min_depth: float = 0.2
    pose_fn: Callable[[], np.ndarray] | None = None
    points_fn: Callable[[], np.ndarray] | None = None
    observation_space: Any = None  #: the single env's observation space, if known
    env: Any = None  #: the env read (its true state, for the oracles), if any

    def accel_limits(self) -> tuple[float, float] | None:
        """``(a_v_max, a_w_max)`` for :class:`~vservo_gym.policies.AnalyticOptions`: an infinite
        limit (no limit) as 1000, the field's bound (``a dt`` then exceeds any speed step of a
        valid ``dt >= 0.01`` s); ``None`` when neither is limited."""
        a = (float(self.limits.a_v_max), float(self.limits.a_w_max))
        return None if all(np.isinf(a)) else (min(a[0], 1e3), min(a[1], 1e3))


def env_parts(env: Any) -> EnvParts:
    """The :class:`EnvParts` of ``env``: a single Gymnasium env (wrapped or not), a native
    vector env, or already an :class:`EnvParts` (returned as is)."""
    if isinstance(env, EnvParts):
        return env
    try:
        cfg = env.unwrapped.config
        space = getattr(env, "single_action_space", env.action_space)
        obs_space = getattr(env, "single_observation_space", env.observation_space)
    except AttributeError:
        raise TypeError(f"env must be a vservo Parking env (single or native vector) or an EnvParts, "
                        f"got {type(env).__name__}") from None
    return EnvParts(dt=float(cfg.dt), action_space=space, limits=cfg.limits, camera=cfg.effective_camera,
                    min_depth=float(cfg.min_depth), observation_space=obs_space, env=env)


class _ServoBase:
    """Shared bookkeeping: batch handling, clocks, clipping, episode starts."""

    def __init__(self, dt: float, v_max: float | None, w_max: float | None, action_space: Any) -> None:
        if action_space is not None:
            low, high = np.asarray(action_space.low, float), np.asarray(action_space.high, float)
        else:
            vm = np.inf if v_max is None else float(v_max)
            wm = np.inf if w_max is None else float(w_max)
            low, high = np.array([-vm, -wm]), np.array([vm, wm])
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.dt, self.low, self.high = float(dt), low, high
        self._B = 0

    def reset(self) -> None:
        """Forget all episodes: the next call starts a new one in every env."""
        self._B = 0

    def executed(self, command: np.ndarray) -> None:
        """The commands ``(B, 2)`` (env units) the robots applied after this policy's last
        :meth:`predict`, where another policy drove (a DAgger student): the policy's filters
        take them as odometry and its acceleration limits start from them, as if it had driven."""
        if self._B and hasattr(self, "u_prev"):
            u = np.array(command, dtype=float)
            single = self._B == 1 and u.shape == (2,)
            if (u.shape != (self._B, 2) and not single) or not np.isfinite(u).all():
                raise ValueError(f"executed: expected {self._B} finite (v, w) commands of shape ({self._B}, 2), got shape {u.shape}")
            self.u_prev = u.reshape(self._B, 2)

    def _alloc(self, B: int, N: int) -> None:
        self._B = B
        self.t = np.zeros(B)
        self.index = np.zeros(B, dtype=int)
        self._need_start = np.ones(B, dtype=bool)

    def _batch(self, obs: Mapping[str, np.ndarray], episode_start: Any) -> tuple[dict[str, np.ndarray], bool]:
        require_feature_keys(obs, type(self).__name__)
        f = np.asarray(obs["features"], dtype=float)
        single = f.ndim == 2
        o = {k: np.asarray(obs[k])[None] if single else np.asarray(obs[k]) for k in ("features", "visible", "desired")}
        o["features"], o["desired"] = o["features"].astype(float), o["desired"].astype(float)
        B, N = o["features"].shape[:2]
        if B != self._B:
            self._alloc(B, N)
        if episode_start is not None:
            es = np.asarray(episode_start, dtype=bool).reshape(-1)
            self._need_start |= np.broadcast_to(es if es.size != 1 else es[:1], (B,))
        return o, single

    def _finish(self, u: np.ndarray, single: bool, state: Any) -> tuple[np.ndarray, Any]:
        u = np.clip(np.nan_to_num(u, nan=0.0), self.low, self.high).astype(np.float32)
        self.t = self.t + self.dt
        return (u[0] if single else u), state


def _solve_batched(H: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``H x = b`` for ``(B, 3, 3)`` normal matrices; rows that are singular or not finite
    get the pseudo-inverse solution (or 0), so one bad env cannot break the batch."""
    finite = np.isfinite(H).all(axis=(1, 2)) & np.isfinite(b).all(axis=1)
    H, b = np.where(finite[:, None, None], H, np.eye(3)), np.where(finite[:, None], b, 0.0)
    try:
        x = np.linalg.solve(H, b[..., None])[..., 0]
    except np.linalg.LinAlgError:
        x = np.einsum("bij,bj->bi", np.linalg.pinv(H), b)
    return np.where(finite[:, None] & np.isfinite(x), x, 0.0)


def refine_known_structure(m: np.ndarray, m_star: np.ndarray, visible: np.ndarray, inv_kappa: np.ndarray,
                           theta: np.ndarray, t: np.ndarray, iters: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton on the reprojection error (29) with the depth ratios **known**.

    Unknowns ``(theta, t_x, t_y)`` with ``t = T/X_i*``; point ``j`` predicted by Eqs. (11)-(12)
    with ``T/X_j* = inv_kappa[j] t`` (``inv_kappa = X_i*/X_j*``, NaN = unknown: the point is
    left out).  Vectorized over ``B``.  Where fewer than 2 points are usable, the start is
    not finite, or the fit does not lower the cost, the inputs are returned unchanged.

    >>> ms = np.array([[[0.1, -0.15], [-0.1, -0.2], [0.05, -0.08]]])
    >>> from vservo_gym.vision.estimation import predict_image
    >>> k = np.array([[1.0, 0.8, 0.7]]); m = predict_image(np.array([0.2]), np.array([[0.3, -0.1]]), k, ms)
    >>> th, tt = refine_known_structure(m, ms, np.ones((1, 3), bool), k, np.array([0.15]), np.array([[0.2, 0.0]]))
    >>> np.round(th, 6).tolist(), np.round(tt, 6).tolist()
    ([0.2], [[0.3, -0.1]])
    """
    th0, t0 = np.asarray(theta, float), np.asarray(t, float)
    k = np.asarray(inv_kappa, float)
    use = np.asarray(visible, bool) & np.isfinite(k) & np.isfinite(m).all(-1)
    ok = (use.sum(1) >= 2) & np.isfinite(th0) & np.isfinite(t0).all(1)
    k = np.where(use, k, 0.0)
    W = use.astype(float)
    y, z = np.nan_to_num(m[..., 0]), np.nan_to_num(m[..., 1])
    ys, zs = m_star[..., 0], m_star[..., 1]
    th, tx, ty = np.nan_to_num(th0).copy(), np.nan_to_num(t0[:, 0]).copy(), np.nan_to_num(t0[:, 1]).copy()

    def resid(th, tx, ty):
        c, s = np.cos(th)[:, None], np.sin(th)[:, None]
        D = c - ys * s + k * tx[:, None]
        Ny = s + ys * c + k * ty[:, None]
        Dn = np.where(np.abs(D) > 1e-9, D, 1e-9)
        return c, s, D, Dn, Ny, (Ny / Dn - y) * W, (zs / Dn - z) * W

    c, s, D, Dn, Ny, ry, rz = resid(th, tx, ty)
    cost0 = np.sum(ry ** 2 + rz ** 2, axis=1)
    for _ in range(iters):
        dD = -s - ys * c
        J = np.empty(ry.shape + (2, 3))
        J[..., 0, 0] = ((c - ys * s) * Dn - Ny * dD) / Dn ** 2
        J[..., 0, 1] = -Ny * k / Dn ** 2
        J[..., 0, 2] = k / Dn
        J[..., 1, 0] = -zs * dD / Dn ** 2
        J[..., 1, 1] = -zs * k / Dn ** 2
        J[..., 1, 2] = 0.0
        J *= W[..., None, None]
        Jf = J.reshape(J.shape[0], -1, 3)
        r = np.stack([ry, rz], axis=-1).reshape(J.shape[0], -1)
        H = np.einsum("bki,bkj->bij", Jf, Jf) + 1e-12 * np.eye(3)
        g = np.einsum("bki,bk->bi", Jf, r)
        step = _solve_batched(H, -g)
        th, tx, ty = th + step[:, 0], tx + step[:, 1], ty + step[:, 2]
        c, s, D, Dn, Ny, ry, rz = resid(th, tx, ty)
    cost = np.sum(ry ** 2 + rz ** 2, axis=1)
    ok &= np.isfinite(cost) & (cost <= cost0 + 1e-18) & np.all((np.abs(D) > 1e-6) | ~use, axis=1)
    th_out = np.where(ok, th, th0)
    t_out = np.where(ok[:, None], np.stack([tx, ty], axis=1), t0)
    return th_out, t_out
