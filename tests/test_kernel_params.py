"""The kernel's named parameters and state (vservo_gym.sim.params), per-env parameters and
native domain randomization (vservo_gym.sim.randomize)."""
import numpy as np
import pytest

import vservo_gym  # noqa: F401
from vservo_gym.envs.parking import ParkingEnv
from vservo_gym.envs.vector import ParkingVectorEnv
from vservo_gym.sim import ParkingConfig
from vservo_gym.sim import kernel as K
from vservo_gym.sim.kinematics import RobotLimits
from vservo_gym.sim.params import PARAMS, STATE, STATE_COLUMNS, pack_params, unpack_params
from vservo_gym.sim.scenes import RandomSceneSpec
from vservo_gym.vision.camera import CameraIntrinsics

CONFIGS = [
    ParkingConfig(),
    ParkingConfig(scene="experiment", noise_px=0.7, desired_noise_px=0.1, dropout=0.25, latency_steps=1, dt=0.05,
                  limits=RobotLimits(0.4, 1.2, 2.0, 5.0), camera_offset=0.13, min_depth=0.3, position_tol=0.07,
                  terminate_on_success=False, success_rule="reached", park_steps=7, stop_speed=0.03,
                  stop_yaw_rate=0.04, min_visible=3, lost_steps=4, min_distance=0.25, reward_mode="sparse",
                  heading_weight=0.6, effort_weight=0.07, visibility_weight=0.3, success_bonus=4.0, failure_penalty=6.0),
    ParkingConfig(scene="random", n_features=5, random_spec=RandomSceneSpec(max_tries=37),
                  camera=CameraIntrinsics(600.0, 650.0, 320.0, 240.0, 640, 480, (20.0, 10.0))),
]


def _expected(cfg: ParkingConfig, max_steps: int | None) -> dict:
    """Every kernel parameter, from the config's own values."""
    cam, scene, lim, s = cfg.effective_camera, cfg.fixed_scene(), cfg.limits, cfg.random_spec
    (mu, mv), (low, high) = cam.margin_px, cam.normalized_bounds()
    lo = np.array([s.x_range[0], s.y_range[0], s.z_range[0]])
    slo = np.array([s.start_x[0], s.start_y[0], s.start_h[0]])
    return {
        "dt": cfg.dt, "camera_offset": cfg.camera_offset, "min_depth": cfg.min_depth, "position_tol": cfg.position_tol,
        "heading_tol": cfg.heading_tol, "terminate_on_success": float(cfg.terminate_on_success),
        "min_visible": cfg.min_visible, "lost_steps": cfg.lost_steps, "min_distance2": cfg.min_distance ** 2,
        "dense": float(cfg.reward_mode == "dense"), "heading_weight": cfg.heading_weight,
        "effort_weight": cfg.effort_weight, "visibility_weight": cfg.visibility_weight,
        "success_bonus": cfg.success_bonus, "failure_penalty": cfg.failure_penalty, "v_max": lim.v_max,
        "w_max": lim.w_max, "dv": lim.a_v_max * cfg.dt, "dw": lim.a_w_max * cfg.dt, "sigma": cfg.noise_px,
        "desired_sigma": cfg.desired_sigma, "dropout": cfg.dropout, "latency": cfg.latency_steps,
        "fu": cam.fu, "fv": cam.fv, "y_hi": (cam.u0 - mu) / cam.fu, "y_lo": (cam.u0 - cam.width + mu) / cam.fu,
        "z_hi": (cam.v0 - mv) / cam.fv, "z_lo": (cam.v0 - cam.height + mv) / cam.fv, "low_y": low[0],
        "low_z": low[1], "high_y": high[0], "high_z": high[1], "max_steps": max_steps or 0,
        "random": float(scene is None), "parked_rule": float(cfg.success_rule == "parked"),
        "park_steps": cfg.park_steps, "stop_v": cfg.stop_speed, "stop_w": cfg.stop_yaw_rate,
        "start": np.zeros(3) if scene is None else scene.start_pose,
        "jitter": np.zeros(3) if scene is None else scene.start_jitter,
        "scene_lo": lo, "scene_span": np.array([s.x_range[1], s.y_range[1], s.z_range[1]]) - lo,
        "min_abs_z": s.min_abs_height, "start_lo": slo,
        "start_span": np.array([s.start_x[1], s.start_y[1], s.start_h[1]]) - slo,
        "scene_rounds": -(-s.max_tries // K.SCENE_BATCH),
    }


@pytest.mark.parametrize("cfg", CONFIGS, ids=["default", "every_field_set", "random_custom_camera"])
@pytest.mark.parametrize("max_steps", [None, 40])
def test_params_round_trip_every_field(cfg, max_steps):
    """config -> vector -> unpack gives the config's values, every field by name."""
    want = _expected(cfg, max_steps)
    assert set(want) == set(PARAMS.names)  # a new field must be added here
    back = unpack_params(pack_params(cfg, cfg.effective_camera, cfg.fixed_scene(), max_steps))
    for name in PARAMS.names:
        np.testing.assert_array_equal(back[name], want[name], err_msg=name)
    sim = ParkingVectorEnv(num_envs=3, max_episode_steps=max_steps, **{f: getattr(cfg, f) for f in cfg.__dataclass_fields__}).sim
    assert sim.params.shape == (3, PARAMS.size)
    for row in sim.params:
        assert {n: np.asarray(v).tolist() for n, v in unpack_params(row).items()} == \
            {n: np.asarray(v, float).tolist() for n, v in want.items()}


def test_state_columns_are_named_once():
    assert STATE.names == STATE_COLUMNS and K.N_SCALARS == len(STATE_COLUMNS)
    assert (K.STEPS, K.K0, K.V, K.W) == (K.C.steps, K.C.key0, K.C.v, K.C.w)  # old names other modules index with
    env = ParkingEnv()
    env.reset(seed=3)
    env.step(np.array([0.2, 0.1], np.float32))
    S = env.sim.S[0]
    assert S[K.C.steps] == 1 and S[K.C.episode] == 1 and (S[K.C.v], S[K.C.w]) == tuple(env.sim.command[0])
    assert tuple(S[K.C.x : K.C.h + 1]) == tuple(env.pose)


# ------------------------------------------------------------------ per-env parameters
PER_ENV = {1: dict(noise_px=1.5, dropout=0.2), 2: dict(dt=0.05, a_v_max=2.0, latency_steps=1, effort_weight=0.2),
           3: dict(lost_steps=3, min_distance=0.4, reward_mode="sparse", success_rule="reached")}


def _compare_with_singles(envs, singles, seed, steps, check_params=False):
    """Step ``envs`` (next-step autoreset) and the single envs side by side; assert equal."""
    B = envs.num_envs
    vobs, vinfo = envs.reset(seed=seed)
    for i, e in enumerate(singles):
        o, info = e.reset(seed=seed + i)
        for k in o:
            np.testing.assert_array_equal(vobs[k][i], o[k], err_msg=f"reset {k} env {i}")
        if check_params:
            assert {k: v[i] for k, v in vinfo["params"].items() if not k.startswith("_")} == info["params"]
    rng, done, resets = np.random.default_rng(seed), [False] * B, 0
    for t in range(steps):
        actions = rng.uniform(-1, 1, (B, 2)).astype(np.float32)
        vobs, vr, vterm, vtrunc, vinfo = envs.step(actions)
        for i, e in enumerate(singles):
            if done[i]:
                (o, info), r, term, trunc, done[i] = e.reset(), 0.0, False, False, False
                resets += 1
            else:
                o, r, term, trunc, info = e.step(actions[i])
                done[i] = term or trunc
            for k in o:
                np.testing.assert_array_equal(vobs[k][i], o[k], err_msg=f"{k} env {i} t {t}")
            assert (vr[i], vterm[i], vtrunc[i]) == (r, term, trunc), f"env {i} t {t}"
            np.testing.assert_array_equal(vinfo["pose"][i], info["pose"])
            if check_params:
                assert {k: v[i] for k, v in vinfo["params"].items() if not k.startswith("_")} == info["params"]
    return resets


@pytest.mark.parametrize("scene", ["paper", "random"])
def test_per_env_configs_equal_single_envs(scene):
    envs = ParkingVectorEnv(num_envs=4, max_episode_steps=None, scene=scene)
    for i, overrides in PER_ENV.items():
        envs.set_env_config(i, **overrides)
    assert envs.env_config(1).noise_px == 1.5 and envs.env_config(0) == envs.config
    singles = [ParkingEnv(scene=scene, **PER_ENV.get(i, {})) for i in range(4)]
    assert _compare_with_singles(envs, singles, seed=5, steps=250) >= 4  # through autoresets


def test_config_assignment_resets_every_env_to_it():
    envs = ParkingVectorEnv(num_envs=3)
    envs.set_env_config([0, 2], noise_px=2.0)
    assert envs.sim.params[[0, 2], K.I.sigma].tolist() == [2.0, 2.0] and envs.sim.params[1, K.I.sigma] == 0.3
    envs.config = ParkingConfig(noise_px=0.5)
    assert envs.sim.params[:, K.I.sigma].tolist() == [0.5] * 3


@pytest.mark.parametrize("overrides, match", [
    ({"n_features": 3}, r"'n_features' cannot differ per env \(the observation space is shared\)"),
    ({"scene": "experiment"}, "'scene' cannot differ per env"),
    ({"v_max": 0.3}, r"'v_max' cannot differ per env \(the action space is shared\)"),
    ({"noise_px": -1.0}, "noise_px"),
    ({"nosie_px": 1.0}, "unknown parameter"),
])
def test_set_env_config_refuses_in_one_line(overrides, match):
    envs = ParkingVectorEnv(num_envs=2)
    with pytest.raises((TypeError, ValueError), match=match) as e:
        envs.set_env_config(0, **overrides)
    assert "\n" not in str(e.value)


def test_set_env_config_refuses_bad_indices():
    envs = ParkingVectorEnv(num_envs=2)
    for bad in (2, -1, [0, 5], 0.5):
        with pytest.raises(ValueError, match=r"env indices must be ints in \[0, 2\)"):
            envs.set_env_config(bad, noise_px=1.0)


# ------------------------------------------------------------------ domain randomization
RANDOMIZE = {"noise_px": (0.0, 2.0), "dropout": (0.0, 0.3), "a_w_max": (1.0, 3.0)}


def test_randomize_matches_single_envs_seeded_s_plus_i():
    envs = ParkingVectorEnv(num_envs=3, max_episode_steps=None, scene="random", randomize=RANDOMIZE)
    singles = [ParkingEnv(scene="random", randomize=RANDOMIZE) for _ in range(3)]
    assert _compare_with_singles(envs, singles, seed=21, steps=200, check_params=True) >= 3


def test_randomize_is_deterministic_and_redraws_each_episode():
    def draws(seed):
        env = ParkingEnv(randomize=RANDOMIZE)
        out = [env.reset(seed=seed)[1]["params"]]
        out += [env.reset()[1]["params"] for _ in range(7)]
        return env, out

    env, a = draws(4)
    assert a == draws(4)[1] and a != draws(5)[1]
    noise = [p["noise_px"] for p in a]
    assert len(set(noise)) == len(noise) and all(0.0 <= x <= 2.0 for x in noise)
    assert env.sim.params[0, K.I.sigma] == noise[-1] and env.sim.env_config(0).noise_px == noise[-1]
    # the draw is what the episode uses: the same as an env made with that value, same seed
    obs, info = env.reset(seed=9)
    fixed = ParkingEnv(noise_px=info["params"]["noise_px"], dropout=info["params"]["dropout"],
                       a_w_max=info["params"]["a_w_max"])
    obs2, _ = fixed.reset(seed=9)
    for t in range(30):
        for k in obs:
            np.testing.assert_array_equal(obs[k], obs2[k], err_msg=f"{k} t {t}")
        a = np.array([0.3, 0.2 * np.sin(t)], np.float32)
        obs, obs2 = env.step(a)[0], fixed.step(a)[0]


def test_randomize_draws_do_not_depend_on_the_other_fields():
    a = ParkingEnv(randomize={"noise_px": (0.0, 2.0)}).reset(seed=1)[1]["params"]
    b = ParkingEnv(randomize=RANDOMIZE).reset(seed=1)[1]["params"]
    assert a["noise_px"] == b["noise_px"]


def test_no_randomize_no_params_info():
    assert "params" not in ParkingEnv().reset(seed=0)[1]
    assert "params" not in ParkingVectorEnv(num_envs=2).reset(seed=0)[1]


@pytest.mark.parametrize("spec, error, match", [
    ({"noise_px": (1.0, 0.5)}, ValueError, r"randomize\['noise_px'\] must be finite \(low, high\) with low <= high"),
    ({"noise_px": (0.0, 200.0)}, ValueError, r"randomize\['noise_px'\] = \(0.0, 200.0\): noise_px must be in \[0, 100\]"),
    ({"dropout": (0.0, float("nan"))}, ValueError, "must be finite"),
    ({"nosie_px": (0.0, 1.0)}, ValueError, "'nosie_px' is not a real-valued per-env field; randomizable: "),
    ({"latency_steps": (0, 1)}, ValueError, "'latency_steps' is not a real-valued per-env field"),
    ({"n_features": (2, 4)}, ValueError, "randomize: 'n_features' cannot differ per env"),
    ({"noise_px": 0.5}, TypeError, r"randomize\['noise_px'\] must be a pair \(low, high\) of real numbers"),
    ({"noise_px": (0.0, "1")}, TypeError, "must be a pair"),
    ([("noise_px", (0, 1))], TypeError, r"randomize must be None or a dict \{field: \(low, high\)\}, got list"),
])
def test_bad_randomize_specs_give_one_line_errors(spec, error, match):
    for make in (lambda: ParkingEnv(randomize=spec), lambda: ParkingVectorEnv(num_envs=2, randomize=spec)):
        with pytest.raises(error, match=match) as e:
            make()
        assert "\n" not in str(e.value)
