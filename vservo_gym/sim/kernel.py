"""The compiled simulator kernel: one pure per-env reset and step, looped over envs.

Every env of :class:`~vservo_gym.sim.ParkingSim` -- the single env (``B = 1``) and the
vector env (``B = N``) alike -- is advanced by :func:`step_env` and started by
:func:`reset_env`, numba ``@njit`` functions over the env's rows of the state arrays and
its row of the ``(B, P)`` parameter matrix (gymnax's per-env ``EnvParams``; the named
fields of :data:`vservo_gym.sim.params.PARAMS`, filled by :func:`pack_params`, read here as
``P[r, I.dt]``; the state row's columns as ``S[i, C.steps]``).  :func:`step_batch` and
:func:`reset_batch` loop over the envs (the step also in a ``prange`` build, for large
batches); an env's result depends only on its own rows and key, so single and
batched envs cannot drift apart.

Measurement model (Sec. II and VI): the scene's points are projected with Eqs. (3)-(4);
a point is in the field of view when it lies in front of the camera (X > ``min_depth``)
and inside the image less ``camera.margin_px`` (both by the compiled forms of
:mod:`vservo_gym.core.geometry`, as is the angle wrap); Gaussian pixel noise of ``noise_px`` is
added by Box-Muller (float32) from the counter-based uniforms of :mod:`vservo_gym.sim.noise`
(slots ``0..N-1`` radius, ``N..2N-1`` angle, ``2N..3N-1`` dropout); each visible point is
then dropped with probability ``dropout``; with ``latency_steps = 1`` the observation is
the previous frame's.  The desired image is measured once at reset at the goal (noise
``desired_noise_px``, no dropout).

Builds: every function here is compiled without numba's reference counting (``_nrt=False``:
nothing in them allocates) and with ``error_model="numpy"`` (a division by zero gives inf,
it cannot raise; configs are validated before).  Counting the references of the array
arguments costs two atomic operations per array and call, and cost a quarter of the step
(measured with ``perf``); a raise path would keep numba from pruning them.  The step path
(:func:`step_env`, :func:`measure`, :func:`_emit`) is inlined into :func:`step_envs` (the one
loop that both builds of the step call, chunk by chunk) and into :func:`step_one`; the reset
path (:func:`reset_env`) is one shared function.  Both keep the compile short.

Debugging: with ``NUMBA_DISABLE_JIT=1`` in the environment the same functions run as plain
Python (slowly; float32 rounding can then differ in the last bit).
"""
from __future__ import annotations

import math
import types

import numpy as np
import numba
from numba import prange

from vservo_gym.core.jit import njit

from vservo_gym.core.geometry import in_view_one, project_one, wrap
from vservo_gym.core.layout import Layout
from vservo_gym.sim import noise
from vservo_gym.sim.kinematics import arc_step, clip_command
from vservo_gym.sim.params import OUT_B, OUT_F, OUT_I, PARAMS, SCENE_BATCH, STATE, STATE_COLUMNS, pack_params
from vservo_gym.sim.reward import potential, reward_terms

__all__ = ["pack_params", "reset_batch", "step_batch", "step_one", "state_width", "STATE_COLUMNS", "OUT_F", "OUT_B", "OUT_I",
           "PARALLEL_MIN_ENVS"]

I = PARAMS.at  # parameter indices: numba reads a global namedtuple's fields as constants
C = STATE.at  # state-row columns
F, B, J = (Layout(*rows).at for rows in (OUT_F, OUT_B, OUT_I))  # rows of the float, bool and int outputs
N_SCALARS = STATE.size  #: where the per-feature blocks of a state row start
# the old names of the state columns and output rows, for modules that index the arrays
X, Y, H, V, W, POT, NEAR, STEPS, LOST, K0, K1, S0, S1, EPISODE, SETTLE, REACH, PARK = C
F_REW, F_EFF, F_POS, F_HEAD, F_TIME, F_TREACH, F_TPARK = F[:7]
B_TERM, B_TRUNC, B_SUCC, B_REACHED, B_PARKED = B
I_FAIL, I_NVIS = J
P_SIZE = PARAMS.size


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
#: a step's envs in this many chunks (8 per thread numba may start: balanced when one is slow)
CHUNKS = 8 * int(numba.config.NUMBA_NUM_THREADS)
# return codes
OK, BAD_ACTION, NO_SCENE = 0, 1, 2
NO_SCENE_FLAG = -1  # the failure row of an env whose reset found no scene: no reduction, so no NRT in the loops


@njit(cache=True, _nrt=False, error_model="numpy", inline="always")
def measure(S, i, N, x, y, h, base, sigma, dropout, P, r, o_feat, o_vis, o_fov):
    """Measure env ``i``'s points from pose ``(x, y, h)`` with the uniforms of ``base``
    (:func:`vservo_gym.sim.noise.hash_base`): writes features (float32 values, 0 where not
    visible), visibility and field of view at the columns ``o_feat``, ``o_vis``, ``o_fov``
    of state row ``i``; returns ``(n_fov, d2min)``, the count in the field of view and the
    squared planar distance to the nearest point."""
    o_pts = layout(N)[0]
    c, s = math.cos(h), math.sin(h)
    noisy, drop = sigma > 0.0, dropout > 0.0
    sy, sz = sigma / P[r, I.fu], sigma / P[r, I.fv]
    # parameters in locals: the stores into S below would otherwise make LLVM reload them
    min_depth, y_lo, y_hi, z_lo, z_hi = P[r, I.min_depth], P[r, I.y_lo], P[r, I.y_hi], P[r, I.z_lo], P[r, I.z_hi]
    low_y, high_y, low_z, high_z = P[r, I.low_y], P[r, I.high_y], P[r, I.low_z], P[r, I.high_z]
    n_fov, d2min = 0, np.inf
    for j in range(N):
        px, py = S[i, o_pts + 3 * j], S[i, o_pts + 3 * j + 1]
        Xc, yy, zz = project_one(px, py, S[i, o_pts + 3 * j + 2], x, y, c, s, min_depth)  # Eqs. (3)-(4)
        f = in_view_one(Xc, yy, zz, min_depth, y_lo, y_hi, z_lo, z_hi)
        S[i, o_fov + j] = f
        v = f
        if f:
            n_fov += 1
            if drop:
                v = noise.uniform32(base, 2 * N + j) >= dropout
        if v and noisy:  # Box-Muller, pixels mapped to normalized units by Eq. (5)
            rad = math.sqrt(np.float32(-2.0) * math.log(noise.uniform32(base, j)))
            a = np.float32(2.0 * math.pi) * noise.uniform32(base, N + j)
            yy -= rad * math.cos(a) * sy
            zz -= rad * math.sin(a) * sz
        S[i, o_vis + j] = v
        S[i, o_feat + 2 * j] = np.float32(min(max(yy, low_y), high_y)) if v else 0.0
        S[i, o_feat + 2 * j + 1] = np.float32(min(max(zz, low_z), high_z)) if v else 0.0
        dx, dy = px - x, py - y
        d2 = dx * dx + dy * dy
        if d2 < d2min:
            d2min = d2
    return n_fov, d2min


@njit(cache=True, _nrt=False, error_model="numpy")
def _visible_all(S, i, N, x, y, h, P, r):
    o_pts = layout(N)[0]
    c, s = math.cos(h), math.sin(h)
    for j in range(N):
        Xc, yy, zz = project_one(S[i, o_pts + 3 * j], S[i, o_pts + 3 * j + 1], S[i, o_pts + 3 * j + 2], x, y, c, s,
                                 P[r, I.min_depth])
        if not in_view_one(Xc, yy, zz, P[r, I.min_depth], P[r, I.y_lo], P[r, I.y_hi], P[r, I.z_lo], P[r, I.z_hi]):
            return False
    return True


@njit(cache=True, _nrt=False, error_model="numpy")
def sample_scene(S, i, N, k0, k1, P, r):
    """The ``random`` scene of env ``i`` with key ``(k0, k1)``: candidates
    ``SCENE_BATCH`` per counter ``SCENE_COUNTER - k``, each ``3N + 3`` uniforms (points,
    then start); the first with every point in the field of view at the goal and at the
    start is written to the points and the pose of state row ``i``.  Returns False when
    none is found within the spec's ``max_tries``."""
    o_pts = layout(N)[0]
    per = 3 * N + 3
    for k in range(int(P[r, I.scene_rounds])):
        base = noise.hash_base(k0, k1, noise.SCENE_COUNTER - k)
        for b in range(SCENE_BATCH):
            o = b * per
            for j in range(N):
                c = o_pts + 3 * j
                for d in range(3):
                    S[i, c + d] = P[r, I.scene_lo + d] + P[r, I.scene_span + d] * noise.uniform64(base, o + 3 * j + d)
                if abs(S[i, c + 2]) < P[r, I.min_abs_z]:
                    S[i, c + 2] = P[r, I.min_abs_z] if S[i, c + 2] >= 0 else -P[r, I.min_abs_z]
            for d in range(3):
                S[i, C.x + d] = P[r, I.start_lo + d] + P[r, I.start_span + d] * noise.uniform64(base, o + 3 * N + d)
            if _visible_all(S, i, N, 0.0, 0.0, 0.0, P, r) and _visible_all(S, i, N, S[i, C.x], S[i, C.y], S[i, C.h], P, r):
                return True
    return False


@njit(cache=True, _nrt=False, error_model="numpy")
def reset_env(S, i, N, P, r):
    """Start the next episode of env ``i``'s stream: its key is
    :func:`vservo_gym.sim.noise.episode_key` of the stream key and the episode count.  Returns
    False if no random scene was found (see :func:`sample_scene`)."""
    o_pts, o_feat, o_vis, o_des, o_fov, o_pfeat, o_pvis = layout(N)
    k0, k1 = noise.episode_key(np.uint64(S[i, C.stream0]), np.uint64(S[i, C.stream1]), np.uint64(S[i, C.episode]))
    S[i, C.episode] += 1.0
    if P[r, I.random] != 0.0:
        if not sample_scene(S, i, N, k0, k1, P, r):
            return False
    else:
        jb = noise.hash_base(k0, k1, noise.JITTER_COUNTER)
        for d in range(3):
            S[i, C.x + d] = P[r, I.start + d]
            if P[r, I.jitter + d] != 0.0:
                S[i, C.x + d] += (2.0 * noise.uniform64(jb, d) - 1.0) * P[r, I.jitter + d]
    S[i, C.v] = S[i, C.w] = 0.0
    near = np.inf
    for j in range(N):
        near = min(near, S[i, o_pts + 3 * j])
    S[i, C.nearest_x] = near
    S[i, C.steps] = S[i, C.lost] = S[i, C.settle] = 0.0
    S[i, C.reach_step] = S[i, C.park_step] = -1.0
    S[i, C.key0], S[i, C.key1] = k0, k1
    measure(S, i, N, 0.0, 0.0, 0.0, noise.hash_base(k0, k1, noise.DESIRED_COUNTER), P[r, I.desired_sigma], 0.0, P, r,
            o_des, o_vis, o_fov)
    x, y, h = S[i, C.x], S[i, C.y], S[i, C.h]
    measure(S, i, N, x, y, h, noise.hash_base(k0, k1, 0), P[r, I.sigma], P[r, I.dropout], P, r, o_feat, o_vis, o_fov)
    if P[r, I.latency] != 0.0:
        for c in range(3 * N):  # features then visible: the same order in both places
            S[i, o_pfeat + c] = S[i, o_feat + c]
    S[i, C.potential] = potential(math.sqrt(x * x + y * y), wrap(h), P[r, I.heading_weight])
    return True


@njit(cache=True, _nrt=False, error_model="numpy", inline="always")
def _parking(S, i, t, pos, head, v, w, P, r, ob):
    """Update env ``i``'s reach/park bookkeeping after step ``t``; returns ``is_success``.

    Inside = within ``position_tol`` and ``heading_tol``; stopped = the applied ``|v|`` and
    ``|w|`` at most ``stop_speed``, ``stop_yaw_rate``; parked = inside and stopped for the last
    ``park_steps`` steps in a row.  ``success_rule`` "parked" (v1) succeeds when parked,
    "reached" (v0) at any step inside."""
    inside = pos <= P[r, I.position_tol] and abs(head) <= P[r, I.heading_tol]
    if inside and S[i, C.reach_step] < 0.0:
        S[i, C.reach_step] = t
    if inside and abs(v) <= P[r, I.stop_v] and abs(w) <= P[r, I.stop_w]:
        S[i, C.settle] += 1.0
    else:
        S[i, C.settle] = 0.0
    parked = S[i, C.settle] >= P[r, I.park_steps]
    if parked and S[i, C.park_step] < 0.0:
        S[i, C.park_step] = t
    ob[B.reached, i], ob[B.parked, i] = S[i, C.reach_step] >= 0.0, parked
    return parked if P[r, I.parked_rule] != 0.0 else inside


@njit(cache=True, _nrt=False, error_model="numpy", inline="always")
def step_env(S, i, N, v, w, P, r, of, ob, oi):
    """Advance env ``i`` by ``dt`` with the command ``(v, w)``: command limits, exact arc,
    measurement, termination and :func:`vservo_gym.sim.reward.reward_terms` (the reward and its terms)."""
    o_pts, o_feat, o_vis, o_des, o_fov, o_pfeat, o_pvis = layout(N)
    v, w = clip_command(v, w, S[i, C.v], S[i, C.w], P[r, I.v_max], P[r, I.w_max], P[r, I.dv], P[r, I.dw])
    S[i, C.v], S[i, C.w] = v, w
    x, y, h = arc_step(S[i, C.x], S[i, C.y], S[i, C.h], v, w, P[r, I.dt], P[r, I.camera_offset])
    S[i, C.x], S[i, C.y], S[i, C.h] = x, y, h
    t = S[i, C.steps] + 1.0
    S[i, C.steps] = t
    base = noise.hash_base(np.uint64(S[i, C.key0]), np.uint64(S[i, C.key1]), np.uint64(t))
    if P[r, I.latency] != 0.0:  # observe the previous frame, keep this one for the next step
        for c in range(3 * N):
            S[i, o_feat + c] = S[i, o_pfeat + c]
        n_fov, d2min = measure(S, i, N, x, y, h, base, P[r, I.sigma], P[r, I.dropout], P, r, o_pfeat, o_pvis, o_fov)
    else:
        n_fov, d2min = measure(S, i, N, x, y, h, base, P[r, I.sigma], P[r, I.dropout], P, r, o_feat, o_vis, o_fov)
    pos, head = math.sqrt(x * x + y * y), wrap(h)
    success = _parking(S, i, t, pos, head, v, w, P, r, ob)
    lost = S[i, C.lost] + 1.0 if n_fov < P[r, I.min_visible] else 0.0
    S[i, C.lost] = lost
    failure = 1 if lost >= P[r, I.lost_steps] else (2 if (d2min < P[r, I.min_distance2] or x >= S[i, C.nearest_x]) else 0)
    failed = failure > 0
    vn, wn = v / P[r, I.v_max], w / P[r, I.w_max]
    effort = vn * vn + wn * wn
    phi = potential(pos, head, P[r, I.heading_weight])
    (of[F.reward, i], of[F.term_progress, i], of[F.term_effort, i], of[F.term_visibility, i], of[F.term_bonus, i],
     of[F.term_penalty, i]) = reward_terms(S[i, C.potential], phi, effort, n_fov / N, success, failed, P[r, I.dt],
                                           P[r, I.dense] != 0.0, P[r, I.effort_weight], P[r, I.visibility_weight],
                                           P[r, I.success_bonus], P[r, I.failure_penalty])
    S[i, C.potential] = phi
    of[F.effort, i], of[F.position_error, i], of[F.heading_error, i] = effort, pos, head
    ob[B.terminated, i] = failed or (success and P[r, I.terminate_on_success] != 0.0)
    ob[B.truncated, i] = P[r, I.max_steps] > 0 and t >= P[r, I.max_steps]
    ob[B.is_success, i] = success
    oi[J.failure, i] = failure


@njit(cache=True, _nrt=False, error_model="numpy", inline="always")
def _emit(S, i, N, P, r, of, oi, pose, feat, vis, des):
    """Write env ``i``'s observation and the rest of its output row."""
    o_pts, o_feat, o_vis, o_des, o_fov, o_pfeat, o_pvis = layout(N)
    n = 0
    for j in range(N):
        feat[i, j, 0], feat[i, j, 1] = S[i, o_feat + 2 * j], S[i, o_feat + 2 * j + 1]
        des[i, j, 0], des[i, j, 1] = S[i, o_des + 2 * j], S[i, o_des + 2 * j + 1]
        vis[i, j] = S[i, o_vis + j] != 0.0
        n += vis[i, j]
    oi[J.n_visible, i] = n
    pose[i, 0], pose[i, 1], pose[i, 2] = S[i, C.x], S[i, C.y], of[F.heading_error, i]  # wrap(h), written by step_env or _started
    pose[i, 3], pose[i, 4] = S[i, C.v], S[i, C.w]
    of[F.time, i] = S[i, C.steps] * P[r, I.dt]
    of[F.time_to_reach, i] = S[i, C.reach_step] * P[r, I.dt] if S[i, C.reach_step] >= 0.0 else np.inf
    of[F.time_to_park, i] = S[i, C.park_step] * P[r, I.dt] if S[i, C.park_step] >= 0.0 else np.inf


@njit(cache=True, _nrt=False, error_model="numpy", inline="always")
def _started(S, i, P, r, of, ob, oi, at_start_success):
    x, y = S[i, C.x], S[i, C.y]
    pos, head = math.sqrt(x * x + y * y), wrap(S[i, C.h])
    of[F.reward, i] = of[F.effort, i] = 0.0
    for row in range(F.term_progress, F.term_penalty + 1):
        of[row, i] = 0.0
    ob[B.terminated, i] = ob[B.truncated, i] = False
    oi[J.failure, i] = 0
    of[F.position_error, i], of[F.heading_error, i] = pos, head
    inside = pos <= P[r, I.position_tol] and abs(head) <= P[r, I.heading_tol]
    if inside:  # a start inside the tolerance has reached it at t = 0 (parking needs the dwell)
        S[i, C.reach_step] = 0.0
    ob[B.reached, i], ob[B.parked, i] = inside, False
    ob[B.is_success, i] = at_start_success and inside and P[r, I.parked_rule] == 0.0


def _reset_batch(idx, P, S, of, ob, oi, pose, feat, vis, des):
    N, shared = feat.shape[1], P.shape[0] == 1
    found_all = True
    for k in range(idx.shape[0]):
        i = idx[k]
        r = np.intp(0) if shared else np.intp(i)  # env i's parameter row (one row: shared by every env)
        found_all &= reset_env(S, i, N, P, r)
        _started(S, i, P, r, of, ob, oi, True)
        _emit(S, i, N, P, r, of, oi, pose, feat, vis, des)
    return OK if found_all else NO_SCENE


@njit(cache=True, _nrt=False, error_model="numpy")
def step_envs(lo, hi, act, needs_reset, P, S, of, ob, oi, pose, feat, vis, des):
    """Step the envs ``lo .. hi - 1`` (:func:`step_env`), starting instead the next episode of
    those flagged ``needs_reset``; an env whose reset found no scene is flagged
    ``NO_SCENE_FLAG`` in its failure row.  The one loop body of both builds of :func:`step_batch`."""
    N, shared = feat.shape[1], P.shape[0] == 1
    for i in range(lo, hi):
        r = np.intp(0) if shared else np.intp(i)  # env i's parameter row (one row: shared by every env)
        found = True
        if needs_reset[i]:  # next-step autoreset: the action is ignored, the episode restarts
            found = reset_env(S, i, N, P, r)
            _started(S, i, P, r, of, ob, oi, False)
        else:
            step_env(S, i, N, act[i, 0], act[i, 1], P, r, of, ob, oi)
        _emit(S, i, N, P, r, of, oi, pose, feat, vis, des)
        if not found:
            oi[J.failure, i] = NO_SCENE_FLAG


def _step_batch(act, needs_reset, P, S, of, ob, oi, pose, feat, vis, des, chunks):
    n_envs = S.shape[0]
    for i in range(n_envs):  # validate every action before any env moves
        if not (math.isfinite(act[i, 0]) and math.isfinite(act[i, 1])):
            return BAD_ACTION
    # the envs in chunks, one call of the compiled loop each: the parallel build's prange body
    # stays small, which keeps its compile at seconds (inlined, the loop took numba 30 s)
    chunks = max(1, min(n_envs, chunks))
    for c in prange(chunks):
        step_envs(c * n_envs // chunks, (c + 1) * n_envs // chunks, act, needs_reset, P, S, of, ob, oi, pose, feat, vis, des)
    for i in range(n_envs):  # flagged, not counted: a reduction in a prange loop would need NRT
        if oi[J.failure, i] == NO_SCENE_FLAG:
            return NO_SCENE
    return OK


@njit(cache=True, _nrt=False, error_model="numpy")
def step_one(v, w, P, S, of, ob, oi, pose, feat, vis, des):
    """:func:`_step_batch` for a batch of one env (the single env): the same
    :func:`step_env` and output code, the action as two floats and the outputs returned as
    scalars ``(code, reward, terminated, is_success, failure, n_visible, time, effort,
    position_error, heading_error, reached, parked, time_to_reach, time_to_park)`` and the five reward terms (:data:`REWARD_TERMS` order),
    which saves the single env a dozen numpy calls."""
    if not (math.isfinite(v) and math.isfinite(w)):
        return BAD_ACTION, 0.0, False, False, 0, 0, 0.0, 0.0, 0.0, 0.0, False, False, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    N = feat.shape[1]
    step_env(S, 0, N, v, w, P, 0, of, ob, oi)
    _emit(S, 0, N, P, 0, of, oi, pose, feat, vis, des)
    return (OK, of[F.reward, 0], ob[B.terminated, 0], ob[B.is_success, 0], oi[J.failure, 0], oi[J.n_visible, 0],
            of[F.time, 0], of[F.effort, 0], of[F.position_error, 0], of[F.heading_error, 0], ob[B.reached, 0],
            ob[B.parked, 0], of[F.time_to_reach, 0], of[F.time_to_park, 0], of[F.term_progress, 0],
            of[F.term_effort, 0], of[F.term_visibility, 0], of[F.term_bonus, 0], of[F.term_penalty, 0])


def entry_point(dispatcher, args):
    """The compiled function of ``dispatcher`` for the types of ``args`` (compiled or loaded
    now), called without numba's type dispatch, which costs the single env 0.6 us a step.
    Valid for later calls whose arguments have the same types (dtype, rank, layout); the
    dispatcher itself under ``NUMBA_DISABLE_JIT``."""
    if not hasattr(dispatcher, "overloads"):
        return dispatcher
    sig = tuple(numba.typeof(a) for a in args)
    dispatcher.compile(sig)
    return dispatcher.overloads[sig].entry_point


@njit(cache=True, _nrt=False, error_model="numpy")
def episode_uniforms(S, idx, slots, out):
    """``out[k, j]``: the uniform of slot ``slots[j]`` under counter
    :data:`~vservo_gym.sim.noise.RANDOMIZE_COUNTER` of the key of env ``idx[k]``'s *next*
    episode (the key :func:`reset_env` will derive): the draws of domain randomization."""
    for k in range(idx.shape[0]):
        i = idx[k]
        k0, k1 = noise.episode_key(np.uint64(S[i, C.stream0]), np.uint64(S[i, C.stream1]), np.uint64(S[i, C.episode]))
        base = noise.hash_base(k0, k1, noise.RANDOMIZE_COUNTER)
        for j in range(slots.shape[0]):
            out[k, j] = noise.uniform64(base, slots[j])
    return out


def _build(f, parallel: bool):
    """A numba build of ``f``; the parallel one under its own name, so that numba's cache
    (keyed by the function's name and line) keeps the two builds apart."""
    if parallel:
        f = types.FunctionType(f.__code__, f.__globals__, f.__name__ + "_parallel", f.__defaults__, f.__closure__)
        f.__qualname__ = f.__name__
    return njit(cache=True, parallel=parallel, error_model="numpy", _nrt=False)(f)


# One Python source, a serial and a parallel build of the step: small batches (the single env)
# skip the thread pool; per env the arithmetic is the same code.  Resets are serial: a reset of
# every env costs ~0.35 us per env, once per ``reset()``, less than the parallel build's compile.
_serial = {f.__name__: _build(f, False) for f in (_reset_batch, _step_batch)}
_parallel = {"_step_batch": _build(_step_batch, True)}


def reset_batch(idx, P, S, of, ob, oi, pose, feat, vis, des):
    """Start the next episode of the envs ``idx`` (``P``: one :data:`PARAMS` row per env, or
    one row for all, which saves large batches the rows' memory traffic); returns a code (0 = ok)."""
    return _serial["_reset_batch"](idx, P, S, of, ob, oi, pose, feat, vis, des)


def step_batch(act, needs_reset, P, S, of, ob, oi, pose, feat, vis, des, chooser=None):
    """Step every env (``P``: as for :func:`reset_batch`), starting instead the next episode
    of those flagged ``needs_reset``; returns a code (0 = ok).  ``chooser``: a
    :class:`~vservo_gym.sim.threads.BuildChooser` that picks the build (default: by batch size)."""
    args = (act, needs_reset, P, S, of, ob, oi, pose, feat, vis, des, CHUNKS)
    if chooser is not None:
        return chooser(_serial["_step_batch"], _parallel["_step_batch"], *args)
    return (_parallel if act.shape[0] >= PARALLEL_MIN_ENVS else _serial)["_step_batch"](*args)
