"""A scalar (plain Python floats) stepper of :class:`~vservo_gym.sim.ParkingSim` for one env.

:class:`ScalarParkingSim` is a ``ParkingSim`` with ``num_envs = 1`` whose :meth:`step1`
advances the env with Python floats and the :mod:`math` module instead of numpy calls
on ``(1, N)`` arrays (a batched step costs ~80 numpy calls; this one three, to build the
observation).  It is what the single env :class:`~vservo_gym.envs.parking.ParkingEnv`
steps with.  Resets are scalar too (:meth:`ScalarParkingSim.reset1`, with the scalar
random-scene sampler :func:`sample_random_points1`): under a random policy episodes last
~65 steps, and the batched reset (~500 us) would cost more per step than the step.

State.  Two copies of the state are kept, and exactly one is authoritative at a time:

* the *scalar* copy (Python floats and lists: pose, command, counters, points, the
  latency buffer, the last observation), which :meth:`step1` reads and writes;
* the *numpy* arrays of ``ParkingSim`` (``pose``, ``command``, ``steps``, ``lost``,
  ``key``, ``potential``, ``desired``, ``features``, ``visible``, ``in_fov``,
  ``_pending``, ``_nearest_x``, ``_Px``/``_Py``/``_Pz``), which resets, rendering,
  oracles and the inherited batched :meth:`ParkingSim.step` use.

These attributes are properties here: touching any of them (read or write) first writes
the scalar state back into the arrays, and marks the arrays authoritative, since the
caller may modify them in place; the next :meth:`step1` then reloads the scalar copy
from the arrays (:meth:`load`).  A loop that only calls ``step1`` and the cheap
accessors (:attr:`pose1`, :meth:`observation`, ...) never touches numpy state.  A new
``cfg`` (domain randomization, curricula assign ``sim.cfg``) is picked up at the next
step, as the batched simulator does.

Exactness.  ``step1`` reproduces the batched step operation by operation, in the same
order and precision, so trajectories are bit-identical to ``ParkingSim(config, 1)``
(and hence to the vector env):

* kinematics, projection, reward: float64 arithmetic in the same order (the position
  error is ``sqrt(x*x + y*y)`` on both sides, not ``hypot``, whose libm and Python
  versions round differently); ``math.sin``, ``math.cos`` are checked at import against
  ``np.sin``/``np.cos``, and where they differ the numpy function is called on the scalar
  instead (slower, still exact);
* measurement noise: it depends only on ``(key, step counter)``, not on the state, so it
  is computed ahead in blocks of steps (64 at a reset, with the desired image's, then
  doubling up to 512) with the very numpy code of
  :meth:`ParkingSim._measure` (:func:`vservo_gym.noise.uniform32`, float32 ``log``,
  ``sqrt``, ``cos``, ``sin``), which gives the same float32 values as the batched path
  (numpy's float32 transcendentals are not correctly rounded, so a float64 ``math``
  transcription would differ in the last bit); :func:`~vservo_gym.scalar_twins.bits` and :func:`~vservo_gym.scalar_twins.uniform32` are
  pure-Python transcriptions of the hash, for tests and reference.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from . import noise
from .scalar_twins import cos as _cos, sample_random_points1, sin as _sin, uniform, wrap
from . import sim as _batched
from .sim import FAILURE_NAMES, ParkingConfig, ParkingSim

_FIRST_BLOCK = 64  # steps of noise computed ahead at a reset (doubling up to _MAX_BLOCK)
_MAX_BLOCK = 512

__all__ = ["ScalarParkingSim"]

_PI = math.pi
_TWO_PI = 2 * math.pi
_DESIRED_COUNTER, _JITTER_COUNTER = int(_batched._DESIRED_COUNTER), int(_batched._JITTER_COUNTER)


# --------------------------------------------------------------------------- the simulator
_STATE = ("pose", "command", "steps", "lost", "key", "potential", "desired", "features", "visible", "in_fov",
          "_pending", "_nearest_x", "_Px", "_Py", "_Pz")


class _Synced:
    """A ``ParkingSim`` state array: accessing it brings the arrays up to date and makes
    them authoritative (the scalar copy is reloaded at the next :meth:`step1`)."""

    def __init__(self, name: str) -> None:
        self.slot = "_np" + name

    def __get__(self, obj, owner=None):
        if obj is None:
            return self
        d = obj.__dict__
        if not d["_numpy_ok"]:
            obj._write_back()
        d["_scalar_ok"] = False
        return d[self.slot]

    def __set__(self, obj, value):
        d = obj.__dict__
        if not d["_numpy_ok"]:
            obj._write_back()
        d["_scalar_ok"] = False
        d[self.slot] = value


class ScalarParkingSim(ParkingSim):
    """``ParkingSim(config, 1)`` with a scalar :meth:`step1` and reset; see the module
    docstring.

    Everything of ``ParkingSim`` works unchanged (``reset_env``, the batched ``step``,
    ``errors``, ``points``, the state arrays); :meth:`step1`, :attr:`pose1`,
    :meth:`observation` and :meth:`info` are the fast path.  ``reset_env`` runs the
    scalar reset (:meth:`reset1`): the scene (``random``: :func:`sample_random_points`,
    numpy), the start jitter and the two measurements of :meth:`ParkingSim.reset_envs`.
    """

    def __init__(self, config: ParkingConfig, num_envs: int = 1) -> None:
        if int(num_envs) != 1:
            raise ValueError(f"ScalarParkingSim holds one env, got num_envs={num_envs!r}")
        self.__dict__.update(_numpy_ok=True, _scalar_ok=False)
        super().__init__(config, 1)
        self._cfg = None
        self._blk_key = self._blk_cfg = None
        self._blk_t0 = self._blk_n = 0
        self._blk_size = _FIRST_BLOCK
        self._ny = self._nz = self._keep = None
        self._fixed_ref = None

    # ------------------------------------------------------------ numpy <-> scalar
    def _load_cfg(self) -> None:
        cfg = self.cfg
        self._cfg = cfg
        self._dense = cfg.reward_mode == "dense"
        self._latency = bool(cfg.latency_steps)
        self._noisy = cfg.noise_px > 0
        self._drop = cfg.dropout > 0
        lim = cfg.limits  # as kinematics.limit_command: the acceleration bound per step is a * dt
        self._vm, self._wm, self._dvv, self._dvw = lim.v_max, lim.w_max, lim.a_v_max * cfg.dt, lim.a_w_max * cfg.dt
        self._lo, self._hi = self.low.tolist(), self.high.tolist()
        self._min_d2 = cfg.min_distance**2

    def load(self) -> None:
        """Reload the scalar copy from the numpy arrays (after outside reads or writes)."""
        d = self.__dict__
        if not d["_numpy_ok"]:
            return  # the scalar copy is the newer one
        self._load_cfg()
        g = d.__getitem__
        self._x, self._y, self._h = g("_nppose")[0].tolist()
        self._v, self._w = g("_npcommand")[0].tolist()
        self._t = int(g("_npsteps")[0])
        self._lost = int(g("_nplost")[0])
        self._pot = float(g("_nppotential")[0])
        self._pts = list(zip(g("_np_Px")[0].tolist(), g("_np_Py")[0].tolist(), g("_np_Pz")[0].tolist()))
        self._nx = float(g("_np_nearest_x")[0])
        self._key = tuple(g("_npkey")[0].tolist())
        self._feat = g("_npfeatures")[0].ravel().tolist()
        self._vis = g("_npvisible")[0].tolist()
        self._fov = g("_npin_fov")[0].tolist()
        pf, pv = g("_np_pending")
        self._pfeat, self._pvis = pf[0].ravel().tolist(), pv[0].tolist()
        self._set_desired(g("_npdesired")[0].copy())
        self._pos = math.sqrt(self._x * self._x + self._y * self._y)
        self._head = wrap(self._h)
        d["_scalar_ok"] = True

    def _set_desired(self, desired: np.ndarray) -> None:
        self._desired = desired
        self._goal = np.concatenate([desired.ravel(), np.ones(self.N)]).astype(np.float32)

    def _write_back(self) -> None:
        d = self.__dict__
        N = self.N
        d["_nppose"][0] = (self._x, self._y, self._h)
        d["_npcommand"][0] = (self._v, self._w)
        d["_npsteps"][0] = self._t
        d["_nplost"][0] = self._lost
        d["_nppotential"][0] = self._pot
        d["_npkey"][0] = self._key
        Px, Py, Pz = zip(*self._pts)
        d["_np_Px"][0], d["_np_Py"][0], d["_np_Pz"][0] = Px, Py, Pz
        d["_np_nearest_x"][0] = self._nx
        d["_npdesired"][0] = self._desired
        d["_npfeatures"][0] = np.array(self._feat, dtype=np.float32).reshape(N, 2)
        d["_npvisible"][0] = self._vis
        d["_npin_fov"][0] = self._fov
        pf, pv = d["_np_pending"]
        pf[0] = np.array(self._pfeat, dtype=np.float32).reshape(N, 2)
        pv[0] = self._pvis
        d["_numpy_ok"] = True

    def _ensure_scalar(self) -> None:
        d = self.__dict__
        if not d["_scalar_ok"] or d["cfg"] is not self._cfg:
            if not d["_numpy_ok"]:
                self._write_back()
            self.load()

    # ------------------------------------------------------------ noise ahead
    def _refill(self, t: int, desired: bool = False):
        """Noise of the steps ``t .. t + K - 1`` (and of the desired image first, if
        ``desired``) by the numpy code of ``ParkingSim._measure``; returns the desired
        image's noise rows ``(ny, nz)`` (of ``cfg.desired_sigma``; ``None`` if not asked
        or noise-free)."""
        cfg, N, cam = self._cfg, self.N, self.camera
        K = self._blk_size
        self._blk_size = min(2 * K, _MAX_BLOCK)
        counter = np.arange(t - desired, t + K, dtype=np.int64)
        if desired:
            counter[0] = _DESIRED_COUNTER
        keys = np.empty((counter.size, 2), dtype=np.uint32)
        keys[:] = self._key
        rnd = noise.uniform32(keys, counter.astype(np.uint32), 3 * N)
        sigma, d_sigma = cfg.noise_px, cfg.desired_sigma if desired else 0.0
        out = None
        if sigma > 0 or d_sigma > 0:
            r = np.log(rnd[:, :N])
            r *= np.float32(-2.0)
            np.sqrt(r, out=r)
            a = rnd[:, N : 2 * N]
            a *= np.float32(2.0 * np.pi)
            rc, rs = r * np.cos(a), r * np.sin(a)  # then * (sigma / f): the order of _measure
            if sigma > 0:
                self._ny = (rc[desired:] * (sigma / cam.fu)).tolist()
                self._nz = (rs[desired:] * (sigma / cam.fv)).tolist()
            if d_sigma > 0:
                out = (rc[0] * (d_sigma / cam.fu)).tolist(), (rs[0] * (d_sigma / cam.fv)).tolist()
        if cfg.dropout > 0:
            self._keep = (rnd[desired:, 2 * N :] >= cfg.dropout).tolist()
        self._blk_key, self._blk_cfg, self._blk_t0, self._blk_n = self._key, cfg, t, K
        return out

    def _noise_rows(self, t: int):
        """``(ny, nz, keep)`` rows of step ``t`` (``None`` where that noise is off)."""
        if not (self._noisy or self._drop):
            return None, None, None
        j = t - self._blk_t0
        if not (0 <= j < self._blk_n and self._blk_key == self._key and self._blk_cfg is self._cfg):
            self._refill(t)
            j = 0
        if self._noisy:
            return self._ny[j], self._nz[j], self._keep[j] if self._drop else None
        return None, None, self._keep[j]

    # ------------------------------------------------------------ measurement
    def _measure1(self, x: float, y: float, h: float, ny, nz, keep):
        """``ParkingSim._measure`` of one pose: features (flat, float64 values before the
        float32 rounding), visibility, field of view, count in the field of view and the
        squared planar distance to the nearest point."""
        c, s = _cos(h), _sin(h)
        min_depth = self._cfg.min_depth
        y_hi, y_lo, z_hi, z_lo = self._box
        (lo_y, lo_z), (hi_y, hi_z) = self._lo, self._hi
        feat, vis, fov = [], [], []
        n_fov = 0
        d2min = math.inf
        k = 0
        for px, py, pz in self._pts:
            dx = px - x
            dy = py - y
            X = c * dx + s * dy
            Y = c * dy - s * dx
            if X > min_depth:
                inv = 1.0 / X
                yy = Y * inv
                zz = pz * inv
                f = yy <= y_hi and yy >= y_lo and zz <= z_hi and zz >= z_lo
            else:
                yy, zz, f = Y, pz, False
            if ny is not None:
                yy -= ny[k]
                zz -= nz[k]
            fov.append(f)
            if f:
                n_fov += 1
                if keep is not None:
                    f = keep[k]
            vis.append(f)
            yy = lo_y if yy < lo_y else (hi_y if yy > hi_y else yy)
            zz = lo_z if zz < lo_z else (hi_z if zz > hi_z else zz)
            feat.append(yy * f)
            feat.append(zz * f)
            dx = dx * dx + dy * dy
            if dx < d2min:
                d2min = dx
            k += 1
        return feat, vis, fov, n_fov, d2min

    # ------------------------------------------------------------ reset
    def reset_envs(self, idx, rngs) -> None:
        idx = np.asarray(idx, dtype=np.intp).reshape(-1)
        if idx.size == 1 and len(rngs) == 1:
            self.reset1(rngs[0])
        else:
            super().reset_envs(idx, rngs)

    def reset1(self, rng: np.random.Generator) -> None:
        """``ParkingSim.reset_envs([0], [rng])`` in scalars (the same draws and values)."""
        self._ensure_scalar()
        d = self.__dict__
        cfg = self._cfg
        self._key = key = tuple(noise.draw_key(rng).tolist())
        scene = self._fixed_scene
        if scene is None:
            self._pts, (x, y, h) = sample_random_points1(key, cfg.n_features, cfg.random_spec, self.camera, cfg.min_depth)
        else:  # the points stay those of the arrays (ParkingSim sets them at construction)
            if scene is not self._fixed_ref:
                self._fixed_ref = scene
                self._fixed_start = [float(a) for a in np.asarray(scene.start_pose, dtype=np.float64)]
                jit = np.asarray(scene.start_jitter, dtype=np.float64)
                self._fixed_jitter = jit.tolist() if jit.any() else None
            x, y, h = self._fixed_start
            if self._fixed_jitter is not None:
                (ux, uy, uh), (jx, jy, jh) = uniform(key, _JITTER_COUNTER, 3), self._fixed_jitter
                x, y, h = x + (2.0 * ux - 1.0) * jx, y + (2.0 * uy - 1.0) * jy, h + (2.0 * uh - 1.0) * jh
        d["_numpy_ok"] = False
        self._x, self._y, self._h = x, y, h
        self._v = self._w = 0.0
        self._t = self._lost = 0
        self._nx = min(p[0] for p in self._pts)
        self._blk_size = _FIRST_BLOCK
        des = self._refill(0, desired=True) if (self._noisy or self._drop or cfg.desired_sigma > 0) else None
        ny, nz = des if des is not None else (None, None)
        feat = self._measure1(0.0, 0.0, 0.0, ny, nz, None)[0]
        self._set_desired(np.array(feat, dtype=np.float32).reshape(self.N, 2))
        ny, nz, keep = self._noise_rows(0)
        self._feat, self._vis, self._fov = feat, vis, _ = self._measure1(x, y, h, ny, nz, keep)[:3]
        self._pfeat, self._pvis = (feat, vis) if self._latency else (self._pfeat, self._pvis)
        self._pos = pos = math.sqrt(x * x + y * y)
        self._head = head = wrap(h)
        self._pot = pos + cfg.heading_weight * abs(head)

    # ------------------------------------------------------------ step
    def step1(self, action) -> tuple[float, bool, bool, int, float]:
        """Advance by ``dt`` with command ``action`` (v, w): the batched :meth:`step` for
        one env, returning Python ``(reward, terminated, is_success, failure, effort)``;
        the errors are then :attr:`errors1`."""
        d = self.__dict__
        if not d["_scalar_ok"] or d["cfg"] is not self._cfg:
            self._ensure_scalar()
        if type(action) is np.ndarray and action.shape == (2,):
            v, w = action.tolist()
            if type(v) is not float:
                v, w = np.asarray(action, dtype=np.float64).tolist()
        else:
            a = np.asarray(action, dtype=np.float64)
            if a.size != 2:
                raise ValueError(f"action must have shape (1, 2) (v, w) per env, got shape {a.shape}")
            v, w = a.reshape(2).tolist()
        if not (math.isfinite(v) and math.isfinite(w)):
            raise ValueError(f"action must be finite (v, w), got {[[v, w]]}")
        cfg = self._cfg
        d["_numpy_ok"] = False
        # commands: speed limits, then acceleration limits (np.clip: minimum(maximum(a, lo), hi))
        vm, wm = self._vm, self._wm
        v = -vm if v < -vm else v
        v = vm if v > vm else v
        w = -wm if w < -wm else w
        w = wm if w > wm else w
        pv, pw = self._v, self._w
        lo, hi = pv - self._dvv, pv + self._dvv
        v = lo if v < lo else v
        v = hi if v > hi else v
        lo, hi = pw - self._dvw, pw + self._dvw
        w = lo if w < lo else w
        w = hi if w > hi else w
        self._v, self._w = v, w
        # kinematics.integrate_arc
        dt, off = cfg.dt, cfg.camera_offset
        x, y, h = self._x, self._y, self._h
        dh = w * dt
        if off:
            x, y = x - off * _cos(h), y - off * _sin(h)
        half = 0.5 * dh
        chord = v * dt * (_sin(half) / half if half != 0 else 1.0)
        mid = h + half
        x = x + chord * _cos(mid)
        y = y + chord * _sin(mid)
        h = h + dh
        if off:
            x += off * _cos(h)
            y += off * _sin(h)
        self._x, self._y, self._h = x, y, h
        self._t = t = self._t + 1
        # measurement (ParkingSim._measure / _observe)
        if self._noisy or self._drop:
            ny, nz, keep = self._noise_rows(t)
        else:
            ny = nz = keep = None
        feat, vis, fov, n_fov, d2min = self._measure1(x, y, h, ny, nz, keep)
        self._fov = fov
        if self._latency:
            self._feat, self._vis = self._pfeat, self._pvis
            self._pfeat, self._pvis = feat, vis
        else:
            self._feat, self._vis = feat, vis
        # errors, termination, reward
        pos = math.sqrt(x * x + y * y)  # as ParkingSim.errors: sqrt is correctly rounded in both
        self._pos = pos
        self._head = head = (h + _PI) % _TWO_PI - _PI
        ahead = abs(head)
        success = pos <= cfg.position_tol and ahead <= cfg.heading_tol
        self._lost = lost = self._lost + 1 if n_fov < cfg.min_visible else 0
        if lost >= cfg.lost_steps:
            failure = 1
        else:
            failure = 2 if (d2min < self._min_d2 or x >= self._nx) else 0
        failed = failure > 0
        terminated = (failed or success) if cfg.terminate_on_success else failed
        v /= vm
        w /= wm
        effort = v * v + w * w
        if self._dense:
            pot = pos + cfg.heading_weight * ahead
            reward = (self._pot - pot) - dt * (cfg.effort_weight * effort + cfg.visibility_weight * (1.0 - n_fov / self.N))
            self._pot = pot
        else:
            reward = success - 1.0
        reward += cfg.success_bonus * success - cfg.failure_penalty * failed
        return reward, terminated, success, failure, effort

    # ------------------------------------------------------------ cheap views
    @property
    def pose1(self) -> tuple[float, float, float]:
        """``(x, y, h)`` (h not wrapped) as floats, without touching the arrays."""
        self._ensure_scalar()
        return self._x, self._y, self._h

    @property
    def errors1(self) -> tuple[float, float]:
        """Position error and wrapped heading error of the current state, as floats."""
        self._ensure_scalar()
        return self._pos, self._head

    def observation(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Fresh ``(features (N, 2) float32, visible (N,) int8, desired (N, 2) float32)``."""
        self._ensure_scalar()
        return (np.array(self._feat, dtype=np.float32).reshape(self.N, 2), np.array(self._vis, dtype=np.int8),
                self._desired.copy())

    def goal_observation(self) -> tuple[np.ndarray, np.ndarray]:
        """``ParkingGoalEnv``'s flat ``[features, visible]`` of the current and the desired image."""
        self._ensure_scalar()
        return np.array(self._feat + self._vis, dtype=np.float32), self._goal.copy()

    def info(self, failure: int, is_success: bool | None) -> dict[str, Any]:
        """The single env's ``info`` (see :class:`~vservo_gym.envs.parking.ParkingEnv`)."""
        self._ensure_scalar()
        pos, head = self._pos, self._head
        if is_success is None:
            is_success = pos <= self._cfg.position_tol and abs(head) <= self._cfg.heading_tol
        return {
            "pose": np.array((self._x, self._y, head)),
            "position_error": pos,
            "heading_error": head,
            "n_visible": sum(self._vis),
            "is_success": bool(is_success),
            "failure": FAILURE_NAMES[failure],
            "time": self._t * self._cfg.dt,
        }


for _name in _STATE:
    setattr(ScalarParkingSim, _name, _Synced(_name))
del _name
