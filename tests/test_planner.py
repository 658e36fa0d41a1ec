"""The visibility-aware planner (vservo_gym.policies.planner) and the named benchmark."""
import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import yaml

import vservo_gym
from vservo_gym.envs.benchmark import BENCHMARK, SETTINGS, TEST_SEED, make_vector_env
from vservo_gym.policies import PlannerOptions, PlannerOracle, VisibilityPlanner
from vservo_gym.control.law import polar_law as _polar
from vservo_gym.policies.planner import _n_visible, image_box
from vservo_gym.sim.kinematics import arc_step
from vservo_gym.tools.evaluation import evaluate


def test_image_box_matches_the_simulators_field_of_view():
    """The planner's predicted visibility (shrink 1) is the env's, noise-free and without
    dropout, on the default and the narrow camera: a sign or bound error would break it."""
    for setting in ("benchmark", "narrow_fov"):
        env = make_vector_env(64, setting, noise_px=0.0)
        obs, _ = env.reset(seed=list(range(64)))
        sim = env.sim
        rng = np.random.default_rng(0)
        box = image_box(sim.camera, 1.0)
        agree = 0
        for _ in range(20):
            a = rng.uniform(-1, 1, (64, 2)).astype(np.float32)
            obs, *_ = env.step(a)
            for b in range(64):
                n, _ = _n_visible(sim.pose[b, 0], sim.pose[b, 1], sim.pose[b, 2], sim.points[b], box, sim.cfg.min_depth)
                agree += n == int(sim.in_fov[b].sum())
        assert agree == 20 * 64, f"{setting}: planner and simulator disagree on {20 * 64 - agree} frames"


@pytest.mark.parametrize("backward", [False, True])
def test_tail_law_converges_forward_and_backward(backward):
    """Aicardi et al.'s law (and its rotated-by-pi form) parks the unicycle from poses on
    both sides of the goal; the forward form makes the last approach driving forwards, the
    backward form reversing."""
    for x0, y0, h0 in [(-1.5, 0.4, 0.2), (-1.0, -0.5, -0.3), (0.8, 0.3, 0.1), (0.6, -0.4, 0.0)]:
        x, y, h = x0, y0, h0
        vs = []
        for _ in range(600):
            v, w = _polar(x, y, h, backward, 0.5, 1.0, 1.5, 0.003, 0.003)
            v, w = float(np.clip(v, -1, 1)), float(np.clip(w, -1, 1))
            if 0.02 < np.hypot(x, y) < 0.2:
                vs.append(v)
            x, y, h = arc_step(x, y, h, v, w, 0.1, 0.0)
        assert np.hypot(x, y) < 0.005 and abs(np.arctan2(np.sin(h), np.cos(h))) < 0.01, (backward, x0, y0, h0, x, y, h)
        assert (np.median(vs) < 0) == backward, (x0, y0, h0)


def test_planner_options_are_validated():
    with pytest.raises(ValueError, match="horizon_s"):
        PlannerOptions(horizon_s=float("nan"))
    with pytest.raises(ValueError, match="segments_s"):
        PlannerOptions(horizon_s=1.0, segments_s=(2.0,))
    with pytest.raises(ValueError, match="fov_shrink"):
        PlannerOptions(fov_shrink=0.0)
    with pytest.raises(ValueError, match="camera"):
        VisibilityPlanner()


def test_planner_batch_equals_single_envs():
    """Determinism and batching: the planner's episodes do not depend on how many envs run
    at once (each env is seeded TEST_SEED + k)."""
    kw = BENCHMARK.kwargs()
    one = evaluate("planner", kw, episodes=3, seed=TEST_SEED, num_envs=1, progress=False, max_episode_steps=150)
    three = evaluate("planner", kw, episodes=3, seed=TEST_SEED, num_envs=3, progress=False, max_episode_steps=150)
    assert [r.final_position_error for r in one.records] == [r.final_position_error for r in three.records]
    assert [r.steps for r in one.records] == [r.steps for r in three.records]


@pytest.mark.slow
def test_planner_parks_where_the_papers_law_loses_the_features():
    """On held-out benchmark episodes the image-based planner and its true-state twin park
    (nearly) all, while the paper's law loses features in some; the planner keeps features
    in view (the visibility terms matter: without them the narrow FOV loses more)."""
    kw, n = BENCHMARK.kwargs(), 24
    res = {name: evaluate(name, kw, episodes=n, seed=TEST_SEED, num_envs=n, progress=False).summary()
           for name in ("planner", "planner_oracle", "analytic")}
    assert res["planner"]["successes"] >= n - 1 and res["planner_oracle"]["successes"] >= n - 1, res
    assert res["analytic"]["failures"].get("features_lost", 0) >= 2
    assert res["planner"]["failures"].get("features_lost", 0) == 0
    narrow = SETTINGS["narrow_fov"].kwargs()
    blind = PlannerOptions(visibility_weight=0.0, lost_weight=0.0)
    lost = {}
    for name, opts in (("aware", None), ("blind", blind)):
        r = evaluate(lambda envs, o=opts: PlannerOracle.from_env(envs, options=o), narrow, episodes=n, seed=TEST_SEED,
                     num_envs=n, progress=False).summary()
        lost[name] = r["failures"].get("features_lost", 0)
    assert lost["blind"] >= lost["aware"] + 3, lost


# ----------------------------------------------------------------------------- the benchmark, named
def test_benchmark_ids_build_their_settings():
    assert vservo_gym.BENCHMARK_IDS.keys() == SETTINGS.keys()
    for name, bench in SETTINGS.items():
        env = gym.make(bench.id)
        cfg = env.unwrapped.config
        assert env.spec.max_episode_steps == 1000
        assert (cfg.scene, cfg.num_features, cfg.position_tol) == ("random", 4, 0.05)
        assert cfg.noise_px == (2.0 if name == "noise_2px" else 0.3)
        assert cfg.dropout == (0.3 if name == "dropout_0.3" else 0.0)
        assert env.unwrapped.sim.camera.margin_px == ((140.0, 60.0) if name == "narrow_fov" else (0.0, 0.0))
        venv = gym.make_vec(bench.id, num_envs=2, vectorization_mode="vector_entry_point")
        assert venv.unwrapped.config == cfg
        goal = gym.make(bench.id.replace("ParkingBenchmark", "ParkingGoalBenchmark"))
        assert dataclasses.replace(goal.unwrapped.config, reward_mode=cfg.reward_mode) == cfg  # the goal env's reward is sparse
    with pytest.raises(ValueError, match="unknown benchmark setting"):
        make_vector_env(1, "nope")


def test_training_configs_and_comparison_use_the_benchmark():
    """One definition: the PPO configs train on the benchmark's env kwargs and the
    comparison's narrow FOV is the benchmark's."""
    from vservo_gym.rl.compare.grid import Cell

    v0 = {k: v for k, v in BENCHMARK.kwargs(version=0).items() if k != "success_rule"}  # v0 configs name Parking-v0
    for name, kwargs in (("ppo.yml", v0), ("ppo_motion.yml", v0), ("ppo_park.yml", BENCHMARK.kwargs())):
        block = next(iter(yaml.safe_load(open(f"baselines/configs/{name}")).values()))
        assert block["env_kwargs"] == kwargs, name
    cell = Cell(0.3, 0.0, "narrow").env_kwargs()
    assert cell["camera"] == SETTINGS["narrow_fov"].kwargs()["camera"]


def test_comparison_benchmark_grid_is_the_named_settings():
    """``--grid benchmark`` runs exactly the four named settings."""
    from vservo_gym.rl.compare.grid import grid_cells

    cells = grid_cells("benchmark")
    assert len(cells) == len(SETTINGS)
    for cell, bench in zip(cells, SETTINGS.values()):
        kw, ref = cell.env_kwargs(), bench.kwargs()
        assert (kw["noise_px"], kw["dropout"], kw["n_features"], kw["scene"]) == \
            (ref["noise_px"], ref["dropout"], ref["n_features"], ref["scene"]), bench.name
        assert kw.get("camera") == ref.get("camera"), bench.name


def test_training_curves_interpolate_wall_time(tmp_path):
    from baselines.curves import write_curves

    rows = "time/total_timesteps,time/time_elapsed,eval/success_rate\n0,0,\n1000,60,\n1500,,0.5\n2000,180,\n"
    (tmp_path / "run_progress.csv").write_text(rows)
    np.savez(tmp_path / "run_evaluations.npz", timesteps=np.array([1500, 2000]),
             successes=np.array([[1, 0, 1, 0], [1, 1, 1, 1]], float))
    res = write_curves(tmp_path, plots=False)
    r = res["runs"]["run"]
    np.testing.assert_allclose(r["wall_min"], [2.0, 3.0])  # 1500 steps: halfway between 60 s and 180 s
    np.testing.assert_allclose(r["success"], [0.5, 1.0])
    md = (tmp_path / "curves.md").read_text()
    assert "| 1,500 | 2.0 | 0.50 [0.15, 0.85] |" in md


def test_cli_evaluate_runs_a_benchmark_setting(capsys):
    from vservo_gym.tools.evaluation import main

    assert main(["--policy", "planner_oracle", "--benchmark", "dropout_0.3", "--episodes", "2", "--num-envs", "2",
                 "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "dropout=0.3" in out and "seeds 20000000..20000001" in out and "2/2" in out
