"""Sweeps on Ray (vservo_gym.rl.distributed): the comparison grid and the multi-seed training
give the same numbers and files on a local 2-worker Ray as the plain local run."""
from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")
torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")
torch.set_num_threads(1)

from baselines import sweep  # noqa: E402
from vservo_gym.rl import distributed  # noqa: E402
from vservo_gym.rl.compare import grid as compare, ray_tasks as compare_ray, study  # noqa: E402

TINY_PPO = """vservo/Parking-v1:
  n_timesteps: 1024
  policy: MlpPolicy
  n_envs: 4
  n_steps: 64
  batch_size: 128
  n_epochs: 2
  normalize: true
  policy_kwargs: "dict(net_arch=[32, 32])"
  env_kwargs:
    scene: random
    max_episode_steps: 50
  eval_n_envs: 2
"""


@pytest.fixture(scope="module")
def local_ray():
    """One local 2-CPU Ray for the module (map_tasks reuses an initialized Ray).  Its workers'
    output is not forwarded: Ray forwards it asynchronously, and a training task's late progress
    bar landed in a later test's captured stderr (test_bad_address_is_one_line_exit_2 counts the
    CLI's error lines there)."""
    if ray.is_initialized():
        ray.shutdown()
    distributed.init_local(num_cpus=2, log_to_driver=False)
    yield "local"
    ray.shutdown()


def _assert_same_episodes(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k, v in a.items():
        w = b[k]
        if k == "trace":
            assert v.keys() == w.keys()
            for s in v:
                for f in ("pose", "uv", "points", "desired_uv"):
                    np.testing.assert_array_equal(v[s][f], w[s][f])
        elif v.dtype == object:
            assert list(v) == list(w), k
        else:
            np.testing.assert_array_equal(v, w, err_msg=k)


def _without_timing(text: str) -> str:
    skip = ("Runtime ", ' "runtime_s"', '  "analytic"', '  "planner"', '  "ppo_park"')
    return "\n".join(line for line in text.splitlines() if not line.startswith(skip))


def test_compare_on_ray_equals_local(tmp_path, local_ray):
    """2 built-in policies (one Ray task per cell) and a shipped agent (one task, the local batch)."""
    pols = ["analytic", "planner", "ppo_park"]
    kw = {"grid": "small", "episodes": 4, "max_steps": 150, "n_boot": 100, "plots": False, "progress": False}
    kw["agents_dir"] = Path(__file__).resolve().parents[1] / "baselines" / "candidates"  # 0.6.0 ships no agent
    here = study.run_comparison(pols, out=tmp_path / "local", **kw)
    there = study.run_comparison(pols, out=tmp_path / "ray", ray_address=local_ray, **kw)
    assert repr(here["rows"]) == repr(there["rows"])  # exact floats (repr, as NaN != NaN)
    for name in pols:
        _assert_same_episodes(here["episodes"][name], there["episodes"][name])
    assert (tmp_path / "local" / "summary.csv").read_bytes() == (tmp_path / "ray" / "summary.csv").read_bytes()
    for f in ("summary.md", "meta.json"):  # the same but for the runtimes
        assert _without_timing((tmp_path / "local" / f).read_text()) == _without_timing((tmp_path / "ray" / f).read_text()), f


def test_distributed_units_keep_agents_whole():
    units = compare_ray.distributed_units(["analytic", "ppo_motion"], 3)
    assert units == [("analytic", [0]), ("analytic", [1]), ("analytic", [2]), ("ppo_motion", [0, 1, 2])]


def test_sweep_on_ray_equals_local(tmp_path, local_ray):
    cfg = tmp_path / "tiny.yml"
    cfg.write_text(TINY_PPO)
    extra = ["--eval-freq", "256", "--eval-episodes", "4", "--save-freq", "100000"]
    here = sweep.run_sweep(str(cfg), [0, 1], 512, tmp_path / "local", extra=extra)
    there = sweep.run_sweep(str(cfg), [0, 1], 512, tmp_path / "ray", extra=extra, ray_address=local_ray)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert strip(here["rows"]) == strip(there["rows"])  # bit-equal: SB3 PPO on CPU, one torch thread, per seed
    assert [r["seed"] for r in here["rows"]] == [0, 1] and here["rows"][0]["final_step"] == 512
    assert here["rows"][0]["final_mean_return"] != here["rows"][1]["final_mean_return"]
    for d in ("local", "ray"):
        assert (tmp_path / d / "seed_1" / "final.zip").is_file() and (tmp_path / d / "summary.md").is_file()
    csv = (tmp_path / "local" / "summary.csv").read_text().splitlines()
    assert csv[0].startswith("seed,final_step") and [line.split(",")[0] for line in csv[1:]] == ["0", "1", "mean", "ci_low", "ci_high"]


def _refused_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("address", ["127.0.0.1:{port}", "not-an-address"])
def test_bad_address_is_one_line_exit_2(tmp_path, capsys, address):
    address = address.format(port=_refused_port())
    with pytest.raises(SystemExit) as e:
        study.main(["--ray", address, "--grid", "small", "--episodes", "1", "--out", str(tmp_path / "c"), "--no-progress"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--ray" in err and address in err
    with pytest.raises(SystemExit) as e:
        sweep.main(["--config", "baselines/configs/ppo.yml", "--seeds", "0", "--ray", address, "--out", str(tmp_path / "s")])
    assert e.value.code == 2 and len(capsys.readouterr().err.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists() and not (tmp_path / "s").exists()


def _crashing_task(marker_dir: str, always: bool):
    """A task whose worker dies (os._exit, as a killed worker) on task 1: once (a marker file says
    it already did) or every time; defined here so that Ray pickles it by value."""

    def task(i: int) -> int:
        import os
        from pathlib import Path

        marker = Path(marker_dir) / f"attempt_{i}"
        attempts = int(marker.read_text()) if marker.exists() else 0
        marker.write_text(str(attempts + 1))
        if i == 1 and (always or attempts == 0):
            os._exit(1)
        return 10 * i

    return task


def test_a_killed_worker_is_retried_and_the_finished_tasks_kept(tmp_path, local_ray):
    done = []
    out = distributed.map_tasks(_crashing_task(str(tmp_path), always=False), [(0,), (1,), (2,)], local_ray,
                                on_done=lambda i, r: done.append(i), retries=1)
    assert out == [0, 10, 20] and sorted(done) == [0, 1, 2]
    runs = {i: int((tmp_path / f"attempt_{i}").read_text()) for i in range(3)}
    assert runs == {0: 1, 1: 2, 2: 1}  # only the killed task ran again


def test_retries_spent_fail_in_one_line_naming_the_cell(tmp_path, local_ray):
    labels = ["policy analytic, cell noise=0.3px dropout=0 fov=default", "policy pbvs, cell noise=2px dropout=0.3 fov=narrow",
              "policy oracle, cell noise=0px dropout=0 fov=default"]
    with pytest.raises(distributed.DistributedError) as e:
        distributed.map_tasks(_crashing_task(str(tmp_path), always=True), [(0,), (1,), (2,)], local_ray, retries=1, labels=labels)
    msg = str(e.value)
    assert len(msg.splitlines()) == 1 and msg.startswith(labels[1] + ": its Ray worker died 2 times")
    assert int((tmp_path / "attempt_1").read_text()) == 2


def test_compare_on_ray_names_each_task_by_its_policy_and_cell(monkeypatch):
    seen = {}

    def fake_map_tasks(fn, args, address, num_cpus, on_done=None, labels=None, **kw):
        seen["labels"], seen["retries"] = labels, kw.get("retries")
        raise distributed.DistributedError(f"{labels[1]}: its Ray worker died 3 times")

    monkeypatch.setattr(distributed, "map_tasks", fake_map_tasks)
    cells = compare.grid_cells("small")
    with pytest.raises(distributed.DistributedError, match="policy analytic, cell noise=0.3px dropout=0.3 fov=default"):
        compare_ray.run_distributed(["analytic", "ppo_park"], cells, (1, "random", 4, 10, 0), [], "x", "local", None, False)
    assert seen["labels"][2] == "policy ppo_park, all 2 cells" and seen["retries"] == compare_ray.RETRIES >= 1
