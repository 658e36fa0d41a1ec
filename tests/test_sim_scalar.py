"""The scalar single-env simulator equals the batched ParkingSim bit for bit."""
import dataclasses

import numpy as np
import pytest

from vservo_gym import noise
from vservo_gym.camera import CameraIntrinsics
from vservo_gym.scenes import EXPERIMENT_CAMERA, PAPER_CAMERA, RandomSceneSpec, make_scene, sample_random_points
from vservo_gym.sim import ParkingConfig, ParkingSim, wrap_angle
from vservo_gym.scalar_twins import bits, sample_random_points1, uniform, uniform32, wrap
from vservo_gym.sim_scalar import ScalarParkingSim

STATE = ("pose", "command", "steps", "lost", "key", "potential", "desired", "features", "visible", "in_fov",
         "_nearest_x", "_Px", "_Py", "_Pz")
OUT = ("reward", "terminated", "is_success", "failure", "effort", "position_error", "heading_error")


def bitwise_equal(a, b, what):
    a, b = np.asarray(a), np.asarray(b)
    assert a.dtype == b.dtype and a.shape == b.shape, what
    assert a.tobytes() == b.tobytes(), f"{what}: {a!r} != {b!r}"


def test_hash_and_uniforms_match_noise_module():
    rng = np.random.default_rng(0)
    keys = rng.integers(0, 2**32, (40, 2), dtype=np.uint64).astype(np.uint32)
    counters = np.array([0, 1, 2, 1000, 2**31, 0xFFFFFFF0, 0xFFFFFFFE, 0xFFFFFFFF], dtype=np.uint32)
    for k in keys:
        K = np.broadcast_to(k, (counters.size, 2))
        kt = tuple(k.tolist())
        np.testing.assert_array_equal(noise._bits(K, counters, 13), [bits(kt, int(c), 13) for c in counters])
        bitwise_equal(noise.uniform(K, counters, 13), np.array([uniform(kt, int(c), 13) for c in counters]), "uniform")
        u32 = np.array([uniform32(kt, int(c), 13) for c in counters])
        bitwise_equal(noise.uniform32(K, counters, 13).astype(np.float64), u32, "uniform32")


def test_libm_transcriptions():
    rng = np.random.default_rng(1)
    a = np.concatenate([rng.uniform(-50, 50, 20000), [np.pi, -np.pi, 3 * np.pi, 0.0, -0.0]])
    bitwise_equal(wrap_angle(a), np.array([wrap(v) for v in a.tolist()]), "wrap")


@pytest.mark.parametrize(
    "n, spec, cam",
    [
        (4, RandomSceneSpec(), PAPER_CAMERA),
        (6, RandomSceneSpec(start_h=(-1.0, 1.0), min_abs_height=0.3), EXPERIMENT_CAMERA),
        (2, RandomSceneSpec(x_range=(1.0, 1.5)), CameraIntrinsics(500.0, 450.0, 300.0, 200.0, 640, 400, (20.0, 10.0))),
    ],
)
def test_random_scene_sampler_matches(n, spec, cam):
    keys = np.random.default_rng(2).integers(0, 2**32, (500, 2), dtype=np.uint64).astype(np.uint32)
    P, S = sample_random_points(keys, n, spec, cam, 0.2)
    for i, k in enumerate(keys.tolist()):
        pts, start = sample_random_points1(tuple(k), n, spec, cam, 0.2)
        bitwise_equal(P[i], np.array(pts), f"points of key {k}")
        bitwise_equal(S[i], np.array(start), f"start of key {k}")


def test_random_scene_sampler_gives_up_like_numpy():
    spec = RandomSceneSpec(start_h=(3.0, 3.1), max_tries=8)  # facing backwards: nothing visible
    with pytest.raises(ValueError, match="no draw in 8 tries") as e1:
        sample_random_points(np.array([[1, 2]], np.uint32), 4, spec, PAPER_CAMERA, 0.2)
    with pytest.raises(ValueError, match="no draw in 8 tries") as e2:
        sample_random_points1((1, 2), 4, spec, PAPER_CAMERA, 0.2)
    assert str(e1.value) == str(e2.value)


JITTERED = dataclasses.replace(make_scene("paper"), start_jitter=(0.3, 0.2, 0.1))
CONFIGS = [
    {},
    {"scene": "random", "n_features": 4},
    {"scene": "random", "n_features": 5, "dropout": 0.2, "latency_steps": 1, "lost_steps": 3},
    {"scene": "random", "n_features": 2, "noise_px": 0.0, "min_visible": 1},
    {"scene": "random", "n_features": 3, "noise_px": 0.0, "dropout": 0.4},
    {"scene": "experiment", "reward_mode": "sparse", "camera_offset": 0.13},
    {"scene": "experiment", "noise_px": 2.0, "dropout": 0.1, "latency_steps": 1, "terminate_on_success": False},
    {"scene": "floor", "a_v_max": np.inf, "a_w_max": np.inf, "camera_offset": -0.05, "min_distance": 0.5},
    {"scene": "random", "noise_px": 0.4, "desired_noise_px": 0.0},
    {"scene": "random", "noise_px": 0.0, "desired_noise_px": 1.0, "latency_steps": 1},
    {"scene": "paper", "noise_px": 0.3, "desired_noise_px": 2.0, "dropout": 0.3},
    {"scene": JITTERED, "noise_px": 0.5, "position_tol": 0.5, "heading_tol": 0.5, "success_bonus": 3.0},
    {"scene": "random", "camera": EXPERIMENT_CAMERA, "n_features": 4, "min_depth": 0.5, "dt": 0.05,
     "heading_weight": 2.0, "effort_weight": 0.3, "visibility_weight": 1.5, "failure_penalty": 4.0},
]


def compare(scal, ref, out1, out, what):
    scalar = dict(zip(OUT, out1 + scal.errors1))
    for name in OUT:
        bitwise_equal(out[name][0], np.asarray(scalar[name], dtype=out[name].dtype), f"{what} {name}")
    for name in STATE:
        bitwise_equal(getattr(ref, name), getattr(scal, name), f"{what} {name}")
    for k in range(2):
        bitwise_equal(ref._pending[k], scal._pending[k], f"{what} pending")


@pytest.mark.parametrize("kwargs", CONFIGS, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items())[:60] or "default")
def test_scalar_sim_equals_batched(kwargs):
    cfg = ParkingConfig.from_kwargs(**kwargs)
    for seed in (0, 1):
        ref, scal = ParkingSim(cfg, 1), ScalarParkingSim(cfg)
        rng_r, rng_s = np.random.default_rng(seed), np.random.default_rng(seed)
        ref.reset_env(0, rng_r)
        scal.reset_env(0, rng_s)
        for name in STATE:  # the reset alone
            bitwise_equal(getattr(ref, name), getattr(scal, name), f"reset {name}")
        act = np.random.default_rng(100 + seed)
        n_resets = 0
        for t in range(250):
            a = act.uniform(-1.5, 1.5, 2) if t % 7 else np.zeros(2)
            a = a.astype(np.float32) if t % 2 else a
            out = ref.step(a[None])
            out1 = scal.step1(a)
            if t % 3 == 0:  # reading the arrays (a sync) must not change the trajectory
                compare(scal, ref, out1, out, f"seed {seed} t {t}")
            if out["terminated"][0] or t % 97 == 96:
                ref.reset_env(0, rng_r)
                scal.reset_env(0, rng_s)
                n_resets += 1
        compare(scal, ref, out1, out, f"seed {seed} end")
        assert n_resets >= 2


def test_outside_writes_and_new_config_are_picked_up():
    cfg = ParkingConfig.from_kwargs(scene="random", dropout=0.1)
    ref, scal = ParkingSim(cfg, 1), ScalarParkingSim(cfg)
    ref.reset_env(0, np.random.default_rng(5))
    scal.reset_env(0, np.random.default_rng(5))
    a = np.array([0.3, 0.2])
    for t in range(30):
        if t == 5:  # teleport (as a test or a user may do through the arrays)
            for s in (ref, scal):
                s.pose[0] = [-1.0, 0.1, 0.05]
                s.command[0] = 0.0
        if t == 12:  # domain randomization / curriculum swap the frozen config mid-episode
            new = dataclasses.replace(cfg, noise_px=1.5, dropout=0.3, latency_steps=1, reward_mode="sparse")
            ref.cfg = scal.cfg = new
        out = ref.step(a[None])
        out1 = scal.step1(a)
        compare(scal, ref, out1, out, f"t {t}")


def test_scalar_views_and_batched_step_on_scalar_sim():
    cfg = ParkingConfig.from_kwargs(scene="random", n_features=4)
    scal, ref = ScalarParkingSim(cfg), ParkingSim(cfg, 1)
    scal.reset_env(0, np.random.default_rng(3))
    ref.reset_env(0, np.random.default_rng(3))
    for _ in range(5):
        scal.step1(np.array([0.4, -0.3], np.float32))
    # the inherited batched step works on the same state and continues the same trajectory
    for _ in range(5):
        ref.step(np.array([[0.4, -0.3]], np.float32))
    out = scal.step(np.array([[0.4, -0.3]], np.float32))
    ref_out = ref.step(np.array([[0.4, -0.3]], np.float32))
    bitwise_equal(out["reward"], ref_out["reward"], "reward")
    feats, vis, des = scal.observation()
    bitwise_equal(feats, ref.features[0], "features")
    bitwise_equal(vis, ref.visible[0].astype(np.int8), "visible")
    bitwise_equal(des, ref.desired[0], "desired")
    assert scal.pose1 == tuple(ref.pose[0].tolist())
    info = scal.info(0, None)
    assert info["position_error"] == ref.errors()[0][0] and info["time"] == float(ref.steps[0] * cfg.dt)
    with pytest.raises(ValueError, match="finite"):
        scal.step1([np.nan, 0.0])
    with pytest.raises(ValueError, match=r"shape \(1, 2\)"):
        scal.step1(np.zeros(3))
    with pytest.raises(ValueError, match="one env"):
        ScalarParkingSim(cfg, 2)


def test_numpy_fallbacks_stay_exact(monkeypatch):
    """Where math.cos/sin disagree with numpy (another libm), sim_scalar calls numpy on
    the scalars; that path must be exact too."""
    import vservo_gym.sim_scalar as ss

    monkeypatch.setattr(ss, "_cos", lambda a: float(np.cos(a)))
    monkeypatch.setattr(ss, "_sin", lambda a: float(np.sin(a)))
    cfg = ParkingConfig.from_kwargs(scene="random", dropout=0.1, camera_offset=0.1)
    ref, scal = ParkingSim(cfg, 1), ScalarParkingSim(cfg)
    ref.reset_env(0, np.random.default_rng(9))
    scal.reset_env(0, np.random.default_rng(9))
    act = np.random.default_rng(0)
    for t in range(60):
        a = act.uniform(-1, 1, 2)
        out, out1 = ref.step(a[None]), scal.step1(a)
        if out["terminated"][0]:
            ref.reset_env(0, np.random.default_rng(t))
            scal.reset_env(0, np.random.default_rng(t))
    compare(scal, ref, out1, out, "fallback")
