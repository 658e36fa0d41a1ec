"""Issue 19, defects 13-15: the long commands check their outputs and inputs before the work, in
one line; an agent runs on the env it was trained on (its stored id and kwargs), and an override
its network cannot take is refused; a killed writer's temporaries are cleaned on the next write."""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from vservo_gym.tools import demo, evaluation, rollout

ROOT = Path(__file__).resolve().parents[1]
PPO_PARK = str(ROOT / "baselines" / "candidates" / "ppo_park.zip")  # 4 features (its .json)
UNWRITABLE = "/proc/nope"  # no folder can be made there, not even by root


def _no_episodes(monkeypatch):
    """Any episode fails the test: the check must come first."""
    monkeypatch.setattr(rollout, "run", lambda *a, **k: pytest.fail("an episode ran before the check"))


def _one_line(err: str) -> str:
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith(("usage:", " "))]
    assert len(lines) == 1, err
    return lines[0]


# ----------------------------------------------------------------------------- outputs before the work
def test_evaluate_json_that_cannot_be_written_is_refused_before_any_episode(monkeypatch, capsys):
    _no_episodes(monkeypatch)
    with pytest.raises(SystemExit) as e:
        evaluation.main(["--episodes", "2", "--no-progress", "--json", f"{UNWRITABLE}/x.json"])
    assert e.value.code == 2
    line = _one_line(capsys.readouterr().err)
    assert "--json" in line and UNWRITABLE in line and "Traceback" not in line


@pytest.mark.parametrize("argv", [["--out", f"{UNWRITABLE}/d", "--steps", "3"],
                                  ["--policy", "planner", "--observation", "image", "--steps", "3"]])
def test_demo_bad_out_or_planner_on_images_is_one_line_before_the_episode(tmp_path, monkeypatch, capsys, argv):
    monkeypatch.setattr(demo, "write_png", lambda *a, **k: pytest.fail("a frame was written before the check"))
    argv = argv if "--out" in argv else argv + ["--out", str(tmp_path / "d")]
    try:
        rc = demo.main(argv)
    except SystemExit as e:
        rc = e.code
    assert rc == 2
    line = _one_line(capsys.readouterr().err)
    assert ("--out" in line and UNWRITABLE in line) or ("observation='image'" in line and "features" in line), line
    assert not (tmp_path / "d").exists() or not any((tmp_path / "d").iterdir())


def test_demo_video_without_moviepy_names_the_projects_extra_before_any_work(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "moviepy", None)  # import moviepy now fails
    with pytest.raises(SystemExit) as e:
        demo.main(["--video", "--steps", "3", "--out", str(tmp_path / "v")])
    assert e.value.code == 2
    line = _one_line(capsys.readouterr().err)
    assert 'pip install "vservo-gym[video]"' in line and "gymnasium[other]" not in line
    assert not (tmp_path / "v").exists()


def test_the_video_extra_exists():
    import tomllib

    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert any(d.startswith("moviepy") for d in extras["video"])


def test_leaderboard_and_reproduce_probe_their_out_before_any_episode(monkeypatch, capsys):
    from vservo_gym.rl.compare import leaderboard
    from vservo_gym.tools import reproduce

    monkeypatch.setattr(leaderboard, "run_leaderboard", lambda *a, **k: pytest.fail("the leaderboard ran"))
    monkeypatch.setattr(reproduce, "reproduce", lambda *a, **k: pytest.fail("reproduce ran"))
    for main in (leaderboard.main, reproduce.main):
        with pytest.raises(SystemExit) as e:
            main(["--out", f"{UNWRITABLE}/x", "--episodes", "1"] if main is leaderboard.main else ["--out", f"{UNWRITABLE}/x", "--quick"])
        assert e.value.code == 2
        line = _one_line(capsys.readouterr().err)
        assert "--out" in line and UNWRITABLE in line


@pytest.mark.parametrize("module, work, argv", [
    ("baselines.train", "train", ["--timesteps", "64"]),
    ("baselines.imitation", "train_bc", []),
    ("baselines.pixels", "train", []),
    ("baselines.sweep", "run_sweep", ["--config", "baselines/configs/ppo_park_ft.yml", "--seeds", "1"]),
    ("baselines.curves", "write_curves", []),
])
def test_training_scripts_probe_their_out_before_any_work(monkeypatch, capsys, module, work, argv):
    import importlib

    mod = importlib.import_module(module)
    monkeypatch.setattr(mod, work, lambda *a, **k: pytest.fail(f"{module}.{work} ran"))
    with pytest.raises(SystemExit) as e:
        mod.main([*argv, "--out", f"{UNWRITABLE}/x"])
    assert e.value.code == 2
    line = _one_line(capsys.readouterr().err)
    assert "--out" in line and UNWRITABLE in line and "cannot write" in line


def test_imitation_refuses_bad_sizes_before_any_data(monkeypatch, capsys):
    from baselines import imitation

    monkeypatch.setattr(imitation, "train_bc", lambda *a, **k: pytest.fail("train_bc ran"))
    for argv, what in ((["--hidden", "64,x"], "--hidden"), (["--envs", "0"], "--envs"), (["--dropout", "nan"], "--dropout")):
        with pytest.raises(SystemExit):
            imitation.main(argv)
        assert what in _one_line(capsys.readouterr().err)


def test_compare_checks_policies_and_out_before_the_grid(tmp_path, monkeypatch, capsys):
    pytest.importorskip("torch")
    from vservo_gym.rl.compare import grid, study

    monkeypatch.setattr(grid, "run_policy", lambda *a, **k: pytest.fail("the grid ran before the check"))
    cases = [(["--policies", "nosuch", "--out", str(tmp_path / "c")], "'nosuch'"),
             (["--policies", "analytic", "--out", f"{UNWRITABLE}/c"], UNWRITABLE),
             (["--policies", "ppo_park", "--agents-dir", str(ROOT / "baselines" / "candidates"), "--scene", "paper",
               "--out", str(tmp_path / "c")], "n_features=4")]
    for argv, word in cases:
        with pytest.raises(SystemExit) as e:
            study.main(argv + ["--grid", "small", "--episodes", "1", "--no-progress"])
        assert e.value.code == 2
        line = _one_line(capsys.readouterr().err)
        assert word in line and line.startswith("vservo-gym compare: error:"), line
    assert not (tmp_path / "c").exists() or not any((tmp_path / "c").iterdir())


# ----------------------------------------------------------------------------- clear errors
def test_an_agent_on_a_scene_with_another_feature_count_is_refused_in_one_line(monkeypatch, capsys):
    pytest.importorskip("stable_baselines3")
    from vservo_gym import cli as root_cli

    _no_episodes(monkeypatch)
    rc = root_cli.main(["evaluate", "--policy", PPO_PARK, "--scene", "paper", "--episodes", "2", "--no-progress"])
    assert rc == 2
    line = _one_line(capsys.readouterr().err)
    assert "n_features=4" in line and "3 features" in line and "paper" in line and "broadcast" not in line


def test_the_planner_on_an_image_observation_is_a_value_error_naming_the_keys():
    with pytest.raises(ValueError, match=r"observation='image' gives \['desired_image', 'image'\]"):
        evaluation.evaluate("planner", {"observation": "image"}, episodes=1, progress=False, max_episode_steps=3)


def test_a_policy_given_an_observation_without_its_keys_names_them():
    from vservo_gym.policies import AnalyticPolicy

    pol = AnalyticPolicy(dt=0.1)
    with pytest.raises(ValueError, match=r"missing \['desired', 'visible'\] in the keys given \['features'\]"):
        pol.predict({"features": np.zeros((3, 2), np.float32)})


def test_an_agent_given_a_wrong_observation_names_the_keys_or_the_feature_count():
    from vservo_gym.rl.zoo import load

    agent = load("ppo_motion", ROOT / "baselines" / "init")
    with pytest.raises(ValueError, match=r"agent 'ppo_motion' reads .*missing \['desired', 'visible'\]"):
        agent.predict({"features": np.zeros((4, 2), np.float32)})
    three = {"features": np.zeros((3, 2), np.float32), "visible": np.ones(3, np.float32), "desired": np.zeros((3, 2), np.float32)}
    with pytest.raises(ValueError, match=r"takes n_features=4, but the observation's features have shape \(3, 2\)"):
        agent.predict(three)


# ----------------------------------------------------------------------------- an agent's own env
class _FakePixelAgent:
    """What the CLI reads of a pixel agent (no network): ``meta``, ``env_kwargs``, ``spec``, ``predict``."""

    def __init__(self, meta: dict, size: int = 36) -> None:
        from vservo_gym.rl.pixels import PixelSpec

        self.meta, self.name = meta, meta.get("name", "pix")
        self.env_kwargs = dict(meta.get("env_kwargs", {}))
        self.spec = PixelSpec(n_features=4, width=size, height=size)
        self.seen: list[tuple] = []

    def reset(self) -> None:
        pass

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        img = np.asarray(obs["image"])
        self.seen.append(img.shape)
        return np.zeros((img.shape[0], 2), np.float32), state


def _hook(agent):
    return SimpleNamespace(known=lambda name: name == "pix", names=lambda: ["pix"], load=lambda name: agent)


def test_an_old_pixel_agent_without_env_id_runs_on_its_benchmark_with_a_warning(tmp_path, capsys):
    pytest.importorskip("torch")
    # a 0.5.0 ppo_pixels sidecar: the sensor only, no env id, no scene
    agent = _FakePixelAgent({"kind": "pixels", "name": "pix", "env_kwargs": {"observation": "image", "image_size": [36, 36]}})
    out = tmp_path / "r.json"
    rc = evaluation.main(["--policy", "pix", "--episodes", "1", "--max-steps", "2", "--no-progress", "--json", str(out)],
                         agents=_hook(agent))
    assert rc == 0
    cap = capsys.readouterr()
    warning = _one_line(cap.err)
    assert warning.startswith("warning: agent pix stores no env_id") and "vservo/ParkingBenchmark-v1" in warning
    kw = json.loads(out.read_text())["env_kwargs"]
    assert kw["scene"] == "random" and kw["n_features"] == 4 and kw["observation"] == "image"  # not the paper scene
    assert "agent pix: trained on vservo/ParkingBenchmark-v1" in cap.out
    assert agent.seen and agent.seen[0][1:] == (36, 36, 3)


def test_a_pixel_agent_keeps_its_sensor_under_benchmark_and_refuses_other_ones(tmp_path, capsys):
    pytest.importorskip("torch")
    meta = {"kind": "pixels", "name": "pix", "env_id": "vservo/ParkingBenchmark-v1",
            "env_kwargs": {"observation": "image", "image_size": [36, 36]}}
    agent = _FakePixelAgent(meta)
    base = ["--policy", "pix", "--episodes", "1", "--max-steps", "2", "--no-progress"]
    assert evaluation.main(base + ["--benchmark", "noise_2px"], agents=_hook(agent)) == 0  # 0.5.0: KeyError 'image'
    cap = capsys.readouterr()
    assert "warning" not in cap.err and "observation=image" in cap.out and "noise_px=2.0" in cap.out
    assert evaluation.main(base + ["--observation", "features"], agents=_hook(agent)) == 2
    assert "reads the observation keys ['desired_image', 'image']" in _one_line(capsys.readouterr().err)
    wrong = _FakePixelAgent(meta, size=40)  # a network for 40x40 on a 36x36 sensor
    assert evaluation.main(base, agents=_hook(wrong)) == 2
    line = _one_line(capsys.readouterr().err)
    assert "40x40" in line and "36x36" in line and not wrong.seen


def test_check_fits_refuses_another_image_size():
    import gymnasium as gym

    from vservo_gym.tools.policy_env import check_fits

    env = gym.make("vservo/ParkingBenchmark-Image-v1")  # 84x84
    with pytest.raises(ValueError, match="takes 64x64 images, but this env renders 84x84"):
        check_fits(_FakePixelAgent({}, size=64), env, "agent ppo_pixels")


def test_a_pixel_agents_sidecar_stores_its_complete_env(tmp_path):
    pytest.importorskip("torch")
    from vservo_gym.rl.pixels import PIXEL_ENV_KWARGS, PixelSpec, sidecar
    from vservo_gym.tools.policy_env import resolve_env_kwargs

    meta = json.loads(json.dumps(sidecar(PixelSpec(n_features=4, width=64, height=64), {**PIXEL_ENV_KWARGS, "image_size": (64, 64)})))
    assert meta["env_id"] == "vservo/ParkingBenchmark-v1"
    kw = resolve_env_kwargs(meta["env_id"], meta["env_kwargs"], "ppo_pixels")
    assert kw["scene"] == "random" and kw["observation"] == "image" and tuple(kw["image_size"]) == (64, 64)


def test_an_agent_env_id_outside_the_package_is_refused_without_importing_it():
    from vservo_gym.tools.policy_env import resolve_env_kwargs

    with pytest.raises(ValueError, match="'plantedmod:X-v0' is not one of vservo_gym's envs"):
        resolve_env_kwargs("plantedmod:X-v0", {}, "agent")
    assert "plantedmod" not in sys.modules


# ----------------------------------------------------------------------------- temporaries of killed writers
def test_evaluate_removes_the_temporaries_a_killed_run_left_and_keeps_fresh_ones(tmp_path, capsys):
    out = tmp_path / "eval.json"
    stale = tmp_path / ".eval.json.k1ll3d_x.tmp"  # tempfile.mkstemp's name for the atomic writer's temporary
    stale.write_text("{half")
    os.utime(stale, (time.time() - 3600, time.time() - 3600))
    other = tmp_path / ".eval.json.backup"  # not a temporary: kept
    other.write_text("mine")
    os.utime(other, (time.time() - 3600, time.time() - 3600))
    assert evaluation.main(["--policy", "zero", "--episodes", "1", "--max-steps", "2", "--no-progress", "--json", str(out)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [".eval.json.backup", "eval.json"]
    from vservo_gym.tools.outputs import remove_stale_temps

    fresh = tmp_path / ".eval.json.abcdefgh.tmp"  # a live writer's (newer than this process's start): kept
    fresh.write_text("{")
    assert remove_stale_temps(out) == [] and fresh.exists()
    assert remove_stale_temps(out, before=time.time() + 1) == [fresh]


def test_a_pixel_agent_names_the_image_size_and_keys_it_takes():
    pytest.importorskip("torch")
    import gymnasium as gym

    from vservo_gym.rl.pixels import PixelAgent, PixelSpec

    agent = PixelAgent(None, PixelSpec(n_features=4, width=64, height=64), {"name": "ppo_pixels"})
    obs, _ = gym.make("vservo/ParkingBenchmark-Image-v0").reset(seed=0)  # 84x84 (the issue's case): 0.5.0 gave SB3's shape error
    with pytest.raises(ValueError, match=r"takes 64x64 RGB images .* image has shape \(84, 84, 3\); make the env with image_size=\(64, 64\)"):
        agent.predict(obs)
    with pytest.raises(ValueError, match=r"missing \['image', 'desired_image'\] in the keys given \['desired', 'features', 'visible'\]"):
        agent.predict(gym.make("vservo/ParkingBenchmark-v0").reset(seed=0)[0])


def test_demo_shows_an_agents_env_and_refuses_a_scene_its_network_cannot_take(tmp_path, monkeypatch, capsys):
    pytest.importorskip("stable_baselines3")
    from vservo_gym import cli as root_cli

    rc = root_cli.main(["demo", "--policy", PPO_PARK, "--scene", "paper", "--steps", "3", "--out", str(tmp_path / "d")])
    assert rc == 2
    cap = capsys.readouterr()
    assert "agent ppo_park: trained on vservo/Parking-v1 (scene='random', n_features=4" in cap.out
    line = _one_line(cap.err)
    assert "n_features=4" in line and "3 features" in line
    assert not (tmp_path / "d").exists() or not any((tmp_path / "d").iterdir())


def test_demo_removes_the_video_folder_of_a_killed_demo(tmp_path, capsys):
    out = tmp_path / "d"
    stale = out / ".tmp-video-123-deadbeef"
    stale.mkdir(parents=True)
    (stale / "part.mp4").write_bytes(b"\0")
    os.utime(stale, (time.time() - 3600, time.time() - 3600))
    assert demo.main(["--policy", "zero", "--steps", "2", "--every", "1", "--out", str(out)]) == 0
    assert not stale.exists() and (out / "summary.json").is_file()


def test_leaderboard_checks_every_agent_before_the_first_episode(tmp_path, monkeypatch, capsys):
    from vservo_gym.rl.compare import leaderboard

    pix = tmp_path / "pix.zip"
    pix.write_bytes(b"")
    monkeypatch.setattr(leaderboard, "_load", lambda name, d: name if name in leaderboard.BUILTIN else _FakePixelAgent({"name": "pix"}))
    monkeypatch.setattr(leaderboard, "evaluate", lambda *a, **k: pytest.fail("an episode ran before the check"))
    with pytest.raises(SystemExit) as e:  # 0.5.0: the planner's episodes ran first, then the agent failed
        leaderboard.main(["--policies", f"planner,{pix}", "--settings", "benchmark", "--episodes", "1", "--out", str(tmp_path / "o")])
    assert e.value.code == 2
    line = _one_line(capsys.readouterr().err)
    assert f"policy {pix} on setting benchmark reads the observation keys ['desired_image', 'image']" in line


@pytest.mark.slow
def test_a_run_killed_between_the_temporary_and_the_rename_leaves_nothing_after_the_next_run(tmp_path):
    import subprocess

    out = tmp_path / "eval.json"
    argv = ["evaluate", "--policy", "zero", "--episodes", "1", "--max-steps", "2", "--no-progress", "--json", str(out)]
    # os._exit where the atomic writer renames: what a SIGKILL at that moment leaves (no cleanup runs)
    killed = ("import os, sys; os.replace = lambda *a: os._exit(9); from vservo_gym.tools import cli; "
              f"sys.exit(cli.main({argv!r}))")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    assert subprocess.run([sys.executable, "-c", killed], cwd=ROOT, env=env, capture_output=True).returncode == 9
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".eval.json.")]  # the killed run's temporary
    done = subprocess.run([sys.executable, "-m", "vservo_gym.tools.cli", *argv], cwd=ROOT, env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["eval.json"]


def test_stale_temporaries_of_a_long_name_are_found_too(tmp_path):
    from vservo_gym.tools.atomic import temp_name
    from vservo_gym.tools.outputs import STARTED, remove_stale_temps

    target = tmp_path / ("r" * 250 + ".json")  # the writer cuts the name part to fit NAME_MAX
    stale = tmp_path / temp_name(target)
    stale.write_text("{")
    # older than this process's start (not "60 s ago": a test worker may have imported outputs long before)
    os.utime(stale, (STARTED - 60, STARTED - 60))
    assert len(stale.name.encode()) <= 255 and not stale.name.startswith("." + target.name)
    assert remove_stale_temps(target) == [stale] and not stale.exists()
