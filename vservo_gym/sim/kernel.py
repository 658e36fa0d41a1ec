"""The compiled simulator kernel: one pure per-env reset and step, looped over envs.

Every env of :class:`~vservo_gym.sim.ParkingSim` -- the single env (``B = 1``) and the
vector env (``B = N``) alike -- is advanced by :func:`step_env` and started by
:func:`reset_env`, numba ``@njit`` functions over the env's rows of the state arrays and
one float64 parameter vector (:func:`pack_params`).  :func:`step_batch` and
:func:`reset_batch` loop over the envs (``prange`` in their parallel builds, used for
large batches); an env's result depends only on its own rows and key, so single and
batched envs cannot drift apart.

Measurement model (Sec. II and VI): the scene's points are projected with Eqs. (3)-(4);
a point is in the field of view when it lies in front of the camera (X > ``min_depth``)
and inside the image less ``camera.margin_px``; Gaussian pixel noise of ``noise_px`` is
added by Box-Muller (float32) from the counter-based uniforms of :mod:`vservo_gym.sim.noise`
(slots ``0..N-1`` radius, ``N..2N-1`` angle, ``2N..3N-1`` dropout); each visible point is
then dropped with probability ``dropout``; with ``latency_steps = 1`` the observation is
the previous frame's.  The desired image is measured once at reset at the goal (noise
``desired_noise_px``, no dropout).

Debugging: with ``NUMBA_DISABLE_JIT=1`` in the environment the same functions run as plain
Python (slowly; float32 rounding can then differ in the last bit).
"""
from __future__ import annotations

import math
import types

import numpy as np
from numba import njit, prange

from vservo_gym.sim import noise
from vservo_gym.sim.kinematics import arc_step, clip_command
from vservo_gym.sim.reward import potential, step_reward

__all__ = ["pack_params", "reset_batch", "step_batch", "step_one", "state_width", "STATE_COLUMNS", "OUT_F", "OUT_B", "OUT_I",
           "PARALLEL_MIN_ENVS"]

# ---- parameter vector (float64) indices
(P_DT, P_OFFSET, P_MIN_DEPTH, P_POS_TOL, P_HEAD_TOL, P_TERM_SUCCESS, P_MIN_VISIBLE, P_LOST_STEPS, P_MIN_DIST2,
 P_DENSE, P_HEAD_W, P_EFFORT_W, P_VIS_W, P_BONUS, P_PENALTY, P_VMAX, P_WMAX, P_DV, P_DW, P_SIGMA, P_DSIGMA,
 P_DROPOUT, P_LATENCY, P_FU, P_FV, P_YHI, P_YLO, P_ZHI, P_ZLO, P_LOW_Y, P_LOW_Z, P_HIGH_Y, P_HIGH_Z, P_MAX_STEPS,
 P_RANDOM, P_PARKED_RULE, P_PARK_STEPS, P_STOP_V, P_STOP_W, P_START, P_JITTER, P_SPEC) = (*range(39), 39, 42, 45)
# random scene spec: lo (3), span (3), min |Z|, start lo (3), start span (3), rounds of 4 candidates
P_SIZE = P_SPEC + 14
SCENE_BATCH = 4  # candidates per scene counter

# ---- state: one float64 row per env (a few arrays keep the per-call dispatch cheap)
#: scalar columns of the state row; then points (3N), features (2N), visible (N),
#: desired image (2N), in field of view (N), and the latency buffer: features (2N), visible (N)
#: ``settle``: consecutive steps inside the tolerance and stopped; ``reach_step``/``park_step``:
#: the step of the first entry into the tolerance / of parking (-1: not yet)
STATE_COLUMNS = ("x", "y", "h", "v", "w", "potential", "nearest_x", "steps", "lost", "key0", "key1",
                 "stream0", "stream1", "episode", "settle", "reach_step", "park_step")
X, Y, H, V, W, POT, NEAR, STEPS, LOST, K0, K1, S0, S1, EPISODE, SETTLE, REACH, PARK = range(17)
N_SCALARS = len(STATE_COLUMNS)  #: where the per-feature blocks of a state row start
#: rows of the per-call outputs: float64 (len(OUT_F), B), bool (len(OUT_B), B), int64
#: (len(OUT_I), B); and ``pose`` (B, 5): x, y, wrapped h, then the applied v, w
#: ``time_to_reach``/``time_to_park``: s since the reset, inf until it happens (NaN would break
#: Gymnasium's determinism check: NaN != NaN); ``reached``: the tolerance was entered at some
#: step of the episode; ``parked``: inside and stopped for ``park_steps``
OUT_F = ("reward", "effort", "position_error", "heading_error", "time", "time_to_reach", "time_to_park")
OUT_B = ("terminated", "truncated", "is_success", "reached", "parked")
OUT_I = ("failure", "n_visible")
F_REW, F_EFF, F_POS, F_HEAD, F_TIME, F_TREACH, F_TPARK = range(7)
B_TERM, B_TRUNC, B_SUCC, B_REACHED, B_PARKED = range(5)
I_FAIL, I_NVIS = range(2)


def state_width(n_features: int) -> int:
    return N_SCALARS + 12 * n_features


@njit(cache=True, inline="always")
def layout(N):
    """Column offsets of points, features, visible, desired, in-FOV, pending features and
    pending visible in a state row of ``N`` features."""
    pts = N_SCALARS
    feat = pts + 3 * N
    vis = feat + 2 * N
    des = vis + N
    fov = des + 2 * N
    pfeat = fov + N
    return pts, feat, vis, des, fov, pfeat, pfeat + 2 * N

#: batches at least this large run the parallel build (thread start-up costs ~10 us)
PARALLEL_MIN_ENVS = 64
# return codes
OK, BAD_ACTION, NO_SCENE = 0, 1, 2


def pack_params(cfg, camera, fixed_scene, max_episode_steps: int | None) -> np.ndarray:
    """The kernel's parameter vector from a :class:`~vservo_gym.sim.ParkingConfig`."""
    p = np.zeros(P_SIZE)
    lim = cfg.limits
    mu, mv = camera.margin_px
    low, high = camera.normalized_bounds()
    p[:P_START] = (
        cfg.dt, cfg.camera_offset, cfg.min_depth, cfg.position_tol, cfg.heading_tol, cfg.terminate_on_success,
        cfg.min_visible, cfg.lost_steps, cfg.min_distance**2, cfg.reward_mode == "dense", cfg.heading_weight,
        cfg.effort_weight, cfg.visibility_weight, cfg.success_bonus, cfg.failure_penalty, lim.v_max, lim.w_max,
        lim.a_v_max * cfg.dt, lim.a_w_max * cfg.dt, cfg.noise_px, cfg.desired_sigma, cfg.dropout, cfg.latency_steps,
        camera.fu, camera.fv, (camera.u0 - mu) / camera.fu, (camera.u0 - camera.width + mu) / camera.fu,
        (camera.v0 - mv) / camera.fv, (camera.v0 - camera.height + mv) / camera.fv, low[0], low[1], high[0], high[1],
        0 if max_episode_steps is None else max_episode_steps, fixed_scene is None, cfg.success_rule == "parked",
        cfg.park_steps, cfg.stop_speed, cfg.stop_yaw_rate,
    )
    if fixed_scene is not None:
        p[P_START : P_START + 3] = fixed_scene.start_pose
        p[P_JITTER : P_JITTER + 3] = fixed_scene.start_jitter
    s = cfg.random_spec
    lo = np.array([s.x_range[0], s.y_range[0], s.z_range[0]])
    slo = np.array([s.start_x[0], s.start_y[0], s.start_h[0]])
    p[P_SPEC : P_SPEC + 3] = lo
    p[P_SPEC + 3 : P_SPEC + 6] = np.array([s.x_range[1], s.y_range[1], s.z_range[1]]) - lo
    p[P_SPEC + 6] = s.min_abs_height
    p[P_SPEC + 7 : P_SPEC + 10] = slo
    p[P_SPEC + 10 : P_SPEC + 13] = np.array([s.start_x[1], s.start_y[1], s.start_h[1]]) - slo
    p[P_SPEC + 13] = max(1, -(-s.max_tries // SCENE_BATCH))
    return p


@njit(cache=True, inline="always")
def wrap(a):
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True, inline="always")
def measure(S, i, N, x, y, h, base, sigma, dropout, p, o_feat, o_vis, o_fov):
    """Measure env ``i``'s points from pose ``(x, y, h)`` with the uniforms of ``base``
    (:func:`vservo_gym.sim.noise.hash_base`): writes features (float32 values, 0 where not
    visible), visibility and field of view at the columns ``o_feat``, ``o_vis``, ``o_fov``
    of state row ``i``; returns ``(n_fov, d2min)``, the count in the field of view and the
    squared planar distance to the nearest point."""
    o_pts = layout(N)[0]
    c, s = math.cos(h), math.sin(h)
    noisy, drop = sigma > 0.0, dropout > 0.0
    sy, sz = sigma / p[P_FU], sigma / p[P_FV]
    # parameters in locals: the stores into S below would otherwise make LLVM reload them
    min_depth, y_lo, y_hi, z_lo, z_hi = p[P_MIN_DEPTH], p[P_YLO], p[P_YHI], p[P_ZLO], p[P_ZHI]
    low_y, high_y, low_z, high_z = p[P_LOW_Y], p[P_HIGH_Y], p[P_LOW_Z], p[P_HIGH_Z]
    n_fov, d2min = 0, np.inf
    for j in range(N):
        dx, dy = S[i, o_pts + 3 * j] - x, S[i, o_pts + 3 * j + 1] - y
        Xc = c * dx + s * dy
        yy, zz, f = 0.0, 0.0, False
        if Xc > min_depth:
            inv = 1.0 / Xc
            yy = (c * dy - s * dx) * inv  # Eq. (4)
            zz = S[i, o_pts + 3 * j + 2] * inv
            f = y_lo <= yy <= y_hi and z_lo <= zz <= z_hi
        S[i, o_fov + j] = f
        v = f
        if f:
            n_fov += 1
            if drop:
                v = noise.uniform32(base, 2 * N + j) >= dropout
        if v and noisy:  # Box-Muller, pixels mapped to normalized units by Eq. (5)
            r = math.sqrt(np.float32(-2.0) * math.log(noise.uniform32(base, j)))
            a = np.float32(2.0 * math.pi) * noise.uniform32(base, N + j)
            yy -= r * math.cos(a) * sy
            zz -= r * math.sin(a) * sz
        S[i, o_vis + j] = v
        S[i, o_feat + 2 * j] = np.float32(min(max(yy, low_y), high_y)) if v else 0.0
        S[i, o_feat + 2 * j + 1] = np.float32(min(max(zz, low_z), high_z)) if v else 0.0
        d2 = dx * dx + dy * dy
        if d2 < d2min:
            d2min = d2
    return n_fov, d2min


@njit(cache=True, inline="always")
def _visible_all(S, i, N, x, y, h, p):
    o_pts = layout(N)[0]
    c, s = math.cos(h), math.sin(h)
    for j in range(N):
        dx, dy = S[i, o_pts + 3 * j] - x, S[i, o_pts + 3 * j + 1] - y
        Xc = c * dx + s * dy
        if not Xc > p[P_MIN_DEPTH]:
            return False
        inv = 1.0 / Xc
        yy, zz = (c * dy - s * dx) * inv, S[i, o_pts + 3 * j + 2] * inv
        if not (p[P_YLO] <= yy <= p[P_YHI] and p[P_ZLO] <= zz <= p[P_ZHI]):
            return False
    return True


@njit(cache=True, inline="always")
def sample_scene(S, i, N, k0, k1, p):
    """The ``random`` scene of env ``i`` with key ``(k0, k1)``: candidates
    ``SCENE_BATCH`` per counter ``SCENE_COUNTER - k``, each ``3N + 3`` uniforms (points,
    then start); the first with every point in the field of view at the goal and at the
    start is written to the points and the pose of state row ``i``.  Returns False when
    none is found within the spec's ``max_tries``."""
    o_pts = layout(N)[0]
    per = 3 * N + 3
    q = P_SPEC
    for k in range(int(p[q + 13])):
        base = noise.hash_base(k0, k1, noise.SCENE_COUNTER - k)
        for b in range(SCENE_BATCH):
            o = b * per
            for j in range(N):
                c = o_pts + 3 * j
                for d in range(3):
                    S[i, c + d] = p[q + d] + p[q + 3 + d] * noise.uniform64(base, o + 3 * j + d)
                if abs(S[i, c + 2]) < p[q + 6]:
                    S[i, c + 2] = p[q + 6] if S[i, c + 2] >= 0 else -p[q + 6]
            for d in range(3):
                S[i, X + d] = p[q + 7 + d] + p[q + 10 + d] * noise.uniform64(base, o + 3 * N + d)
            if _visible_all(S, i, N, 0.0, 0.0, 0.0, p) and _visible_all(S, i, N, S[i, X], S[i, Y], S[i, H], p):
                return True
    return False


@njit(cache=True, inline="always")
def reset_env(S, i, N, p):
    """Start the next episode of env ``i``'s stream: its key is
    :func:`vservo_gym.sim.noise.episode_key` of the stream key and the episode count.  Returns
    False if no random scene was found (see :func:`sample_scene`)."""
    o_pts, o_feat, o_vis, o_des, o_fov, o_pfeat, o_pvis = layout(N)
    k0, k1 = noise.episode_key(np.uint64(S[i, S0]), np.uint64(S[i, S1]), np.uint64(S[i, EPISODE]))
    S[i, EPISODE] += 1.0
    if p[P_RANDOM] != 0.0:
        if not sample_scene(S, i, N, k0, k1, p):
            return False
    else:
        jb = noise.hash_base(k0, k1, noise.JITTER_COUNTER)
        for d in range(3):
            S[i, X + d] = p[P_START + d]
            if p[P_JITTER + d] != 0.0:
                S[i, X + d] += (2.0 * noise.uniform64(jb, d) - 1.0) * p[P_JITTER + d]
    S[i, V] = S[i, W] = 0.0
    near = np.inf
    for j in range(N):
        near = min(near, S[i, o_pts + 3 * j])
    S[i, NEAR] = near
    S[i, STEPS] = S[i, LOST] = S[i, SETTLE] = 0.0
    S[i, REACH] = S[i, PARK] = -1.0
    S[i, K0], S[i, K1] = k0, k1
    measure(S, i, N, 0.0, 0.0, 0.0, noise.hash_base(k0, k1, noise.DESIRED_COUNTER), p[P_DSIGMA], 0.0, p,
            o_des, o_vis, o_fov)
    x, y, h = S[i, X], S[i, Y], S[i, H]
    measure(S, i, N, x, y, h, noise.hash_base(k0, k1, 0), p[P_SIGMA], p[P_DROPOUT], p, o_feat, o_vis, o_fov)
    if p[P_LATENCY] != 0.0:
        for c in range(3 * N):  # features then visible: the same order in both places
            S[i, o_pfeat + c] = S[i, o_feat + c]
    S[i, POT] = potential(math.sqrt(x * x + y * y), wrap(h), p[P_HEAD_W])
    return True


@njit(cache=True, inline="always")
def _parking(S, i, t, pos, head, v, w, p, ob):
    """Update env ``i``'s reach/park bookkeeping after step ``t``; returns ``is_success``.

    Inside = within ``position_tol`` and ``heading_tol``; stopped = the applied ``|v|`` and
    ``|w|`` at most ``stop_speed``, ``stop_yaw_rate``; parked = inside and stopped for the last
    ``park_steps`` steps in a row.  ``success_rule`` "parked" (v1) succeeds when parked,
    "reached" (v0) at any step inside."""
    inside = pos <= p[P_POS_TOL] and abs(head) <= p[P_HEAD_TOL]
    if inside and S[i, REACH] < 0.0:
        S[i, REACH] = t
    if inside and abs(v) <= p[P_STOP_V] and abs(w) <= p[P_STOP_W]:
        S[i, SETTLE] += 1.0
    else:
        S[i, SETTLE] = 0.0
    parked = S[i, SETTLE] >= p[P_PARK_STEPS]
    if parked and S[i, PARK] < 0.0:
        S[i, PARK] = t
    ob[B_REACHED, i], ob[B_PARKED, i] = S[i, REACH] >= 0.0, parked
    return parked if p[P_PARKED_RULE] != 0.0 else inside


@njit(cache=True, inline="always")
def step_env(S, i, N, v, w, p, of, ob, oi):
    """Advance env ``i`` by ``dt`` with the command ``(v, w)``: command limits, exact arc,
    measurement, termination and :func:`vservo_gym.sim.reward.step_reward`."""
    o_pts, o_feat, o_vis, o_des, o_fov, o_pfeat, o_pvis = layout(N)
    v, w = clip_command(v, w, S[i, V], S[i, W], p[P_VMAX], p[P_WMAX], p[P_DV], p[P_DW])
    S[i, V], S[i, W] = v, w
    x, y, h = arc_step(S[i, X], S[i, Y], S[i, H], v, w, p[P_DT], p[P_OFFSET])
    S[i, X], S[i, Y], S[i, H] = x, y, h
    t = S[i, STEPS] + 1.0
    S[i, STEPS] = t
    base = noise.hash_base(np.uint64(S[i, K0]), np.uint64(S[i, K1]), np.uint64(t))
    if p[P_LATENCY] != 0.0:  # observe the previous frame, keep this one for the next step
        for c in range(3 * N):
            S[i, o_feat + c] = S[i, o_pfeat + c]
        n_fov, d2min = measure(S, i, N, x, y, h, base, p[P_SIGMA], p[P_DROPOUT], p, o_pfeat, o_pvis, o_fov)
    else:
        n_fov, d2min = measure(S, i, N, x, y, h, base, p[P_SIGMA], p[P_DROPOUT], p, o_feat, o_vis, o_fov)
    pos, head = math.sqrt(x * x + y * y), wrap(h)
    success = _parking(S, i, t, pos, head, v, w, p, ob)
    lost = S[i, LOST] + 1.0 if n_fov < p[P_MIN_VISIBLE] else 0.0
    S[i, LOST] = lost
    failure = 1 if lost >= p[P_LOST_STEPS] else (2 if (d2min < p[P_MIN_DIST2] or x >= S[i, NEAR]) else 0)
    failed = failure > 0
    vn, wn = v / p[P_VMAX], w / p[P_WMAX]
    effort = vn * vn + wn * wn
    phi = potential(pos, head, p[P_HEAD_W])
    of[F_REW, i] = step_reward(S[i, POT], phi, effort, n_fov / N, success, failed, p[P_DT],
                                p[P_DENSE] != 0.0, p[P_EFFORT_W], p[P_VIS_W], p[P_BONUS], p[P_PENALTY])
    S[i, POT] = phi
    of[F_EFF, i], of[F_POS, i], of[F_HEAD, i] = effort, pos, head
    ob[B_TERM, i] = failed or (success and p[P_TERM_SUCCESS] != 0.0)
    ob[B_TRUNC, i] = p[P_MAX_STEPS] > 0 and t >= p[P_MAX_STEPS]
    ob[B_SUCC, i] = success
    oi[I_FAIL, i] = failure


@njit(cache=True, inline="always")
def _emit(S, i, N, p, of, oi, pose, feat, vis, des):
    """Write env ``i``'s observation and the rest of its output row."""
    o_pts, o_feat, o_vis, o_des, o_fov, o_pfeat, o_pvis = layout(N)
    n = 0
    for j in range(N):
        feat[i, j, 0], feat[i, j, 1] = S[i, o_feat + 2 * j], S[i, o_feat + 2 * j + 1]
        des[i, j, 0], des[i, j, 1] = S[i, o_des + 2 * j], S[i, o_des + 2 * j + 1]
        vis[i, j] = S[i, o_vis + j] != 0.0
        n += vis[i, j]
    oi[I_NVIS, i] = n
    pose[i, 0], pose[i, 1], pose[i, 2] = S[i, X], S[i, Y], wrap(S[i, H])
    pose[i, 3], pose[i, 4] = S[i, V], S[i, W]
    of[F_TIME, i] = S[i, STEPS] * p[P_DT]
    of[F_TREACH, i] = S[i, REACH] * p[P_DT] if S[i, REACH] >= 0.0 else np.inf
    of[F_TPARK, i] = S[i, PARK] * p[P_DT] if S[i, PARK] >= 0.0 else np.inf


@njit(cache=True, inline="always")
def _started(S, i, p, of, ob, oi, at_start_success):
    x, y = S[i, X], S[i, Y]
    pos, head = math.sqrt(x * x + y * y), wrap(S[i, H])
    of[F_REW, i] = of[F_EFF, i] = 0.0
    ob[B_TERM, i] = ob[B_TRUNC, i] = False
    oi[I_FAIL, i] = 0
    of[F_POS, i], of[F_HEAD, i] = pos, head
    inside = pos <= p[P_POS_TOL] and abs(head) <= p[P_HEAD_TOL]
    if inside:  # a start inside the tolerance has reached it at t = 0 (parking needs the dwell)
        S[i, REACH] = 0.0
    ob[B_REACHED, i], ob[B_PARKED, i] = inside, False
    ob[B_SUCC, i] = at_start_success and inside and p[P_PARKED_RULE] == 0.0


def _reset_batch(idx, p, S, of, ob, oi, pose, feat, vis, des):
    N = feat.shape[1]
    bad = 0
    for k in prange(idx.shape[0]):
        i = idx[k]
        if not reset_env(S, i, N, p):
            bad += 1
        _started(S, i, p, of, ob, oi, True)
        _emit(S, i, N, p, of, oi, pose, feat, vis, des)
    return NO_SCENE if bad else OK


def _step_batch(act, needs_reset, p, S, of, ob, oi, pose, feat, vis, des):
    B, N = S.shape[0], feat.shape[1]
    for i in range(B):  # validate every action before any env moves
        if not (math.isfinite(act[i, 0]) and math.isfinite(act[i, 1])):
            return BAD_ACTION
    bad = 0
    for i in prange(B):
        if needs_reset[i]:  # next-step autoreset: the action is ignored, the episode restarts
            if not reset_env(S, i, N, p):
                bad += 1
            _started(S, i, p, of, ob, oi, False)
        else:
            step_env(S, i, N, act[i, 0], act[i, 1], p, of, ob, oi)
        _emit(S, i, N, p, of, oi, pose, feat, vis, des)
    return NO_SCENE if bad else OK


@njit(cache=True)
def step_one(v, w, p, S, of, ob, oi, pose, feat, vis, des):
    """:func:`_step_batch` for a batch of one env (the single env): the same
    :func:`step_env` and output code, the action as two floats and the outputs returned as
    scalars ``(code, reward, terminated, is_success, failure, n_visible, time, effort,
    position_error, heading_error)``, which saves the single env a dozen numpy calls."""
    if not (math.isfinite(v) and math.isfinite(w)):
        return BAD_ACTION, 0.0, False, False, 0, 0, 0.0, 0.0, 0.0, 0.0
    N = feat.shape[1]
    step_env(S, 0, N, v, w, p, of, ob, oi)
    _emit(S, 0, N, p, of, oi, pose, feat, vis, des)
    return (OK, of[F_REW, 0], ob[B_TERM, 0], ob[B_SUCC, 0], oi[I_FAIL, 0], oi[I_NVIS, 0], of[F_TIME, 0],
            of[F_EFF, 0], of[F_POS, 0], of[F_HEAD, 0])


def _build(f, parallel: bool):
    """A numba build of ``f``; the parallel one under its own name, so that numba's cache
    (keyed by the function's name and line) keeps the two builds apart."""
    if parallel:
        f = types.FunctionType(f.__code__, f.__globals__, f.__name__ + "_parallel", f.__defaults__, f.__closure__)
        f.__qualname__ = f.__name__
    return njit(cache=True, parallel=parallel)(f)


# One Python source, a serial and a parallel build: small batches (the single env) skip
# the thread pool; per env the arithmetic is the same code.
_serial = {f.__name__: _build(f, False) for f in (_reset_batch, _step_batch)}
_parallel = {f.__name__: _build(f, True) for f in (_reset_batch, _step_batch)}


def reset_batch(idx, p, S, of, ob, oi, pose, feat, vis, des):
    """Start the next episode of the envs ``idx``; returns a code (0 = ok)."""
    return (_parallel if idx.shape[0] >= PARALLEL_MIN_ENVS else _serial)["_reset_batch"](
        idx, p, S, of, ob, oi, pose, feat, vis, des)


def step_batch(act, needs_reset, p, S, of, ob, oi, pose, feat, vis, des):
    """Step every env, starting instead the next episode of those flagged ``needs_reset``;
    returns a code (0 = ok)."""
    return (_parallel if act.shape[0] >= PARALLEL_MIN_ENVS else _serial)["_step_batch"](
        act, needs_reset, p, S, of, ob, oi, pose, feat, vis, des)
