"""Tests of the batched evaluator and the ``vservo-gym evaluate`` command."""
from __future__ import annotations

import json
from dataclasses import astuple

import gymnasium as gym
import numpy as np
import pytest
from helpers import rollout

import vservo_gym  # noqa: F401  (registers the envs)
from vservo_gym.policies import OraclePolicy
from vservo_gym.tools import cli
from vservo_gym.tools.evaluation import EvaluationResult, evaluate

KW = {"scene": "paper", "noise_px": 0.3, "dropout": 0.1, "terminate_on_success": True}


def _rows(res: EvaluationResult):
    return [astuple(r) for r in res.records]


def _same(a, b) -> bool:
    if len(a) != len(b):
        return False
    for ra, rb in zip(a, b):
        for x, y in zip(ra, rb):
            if isinstance(x, float) and np.isnan(x):
                if not (isinstance(y, float) and np.isnan(y)):
                    return False
            elif x != y:
                return False
    return True


@pytest.mark.slow
def test_results_do_not_depend_on_num_envs():
    # 5 episodes: waves of 4 + 1 with num_envs=4, and a truncation short enough to be fast
    one = evaluate("analytic", KW, episodes=5, seed=7, num_envs=1, progress=False, max_episode_steps=120)
    four = evaluate("analytic", KW, episodes=5, seed=7, num_envs=4, progress=False, max_episode_steps=120)
    assert [r.seed for r in four.records] == [7, 8, 9, 10, 11]
    assert _same(_rows(one), _rows(four))
    assert one.summary() == four.summary() or json.dumps(one.summary(), default=str) == json.dumps(four.summary(), default=str)


@pytest.mark.slow
def test_oracle_on_random_scenes_is_batched_and_does_not_depend_on_num_envs():
    # each env of the batch has its own random scene: the oracle reads every env's points
    kw = {"scene": "random", "noise_px": 0.3}
    one = evaluate("oracle", kw, episodes=6, seed=3, num_envs=1, progress=False, max_episode_steps=800)
    three = evaluate("oracle", kw, episodes=6, seed=3, num_envs=3, progress=False, max_episode_steps=800)
    assert three.num_envs == 3
    assert _same(_rows(one), _rows(three))
    assert any(r.success for r in three.records)


def test_records_follow_the_episode_and_are_deterministic():
    a = evaluate("oracle", {"scene": "paper", "noise_px": 0.0}, episodes=2, num_envs=2, progress=False)
    r = a.records[0]
    assert r.success and r.reached and r.failure == "none" and not r.truncated
    assert r.steps == round(r.time_to_success / 0.1)  # terminates at first success
    assert 3.5 < r.path_length < 8.0 and r.control_effort > 0
    # the low-visibility fraction recomputed on the single env under the same policy: on the
    # paper's scene one feature leaves the image, so part of the episode sees fewer than 3
    env = gym.make("vservo/Parking-v1", scene="paper", noise_px=0.0)
    ro = rollout(env, policy=OraclePolicy.from_env(env), seed=r.seed, until_done=True)
    n_vis = ro.stacked("n_visible")
    assert len(ro) == r.steps and 0 < (n_vis < 3).sum() < r.steps
    assert r.low_visibility_fraction == pytest.approx((n_vis < 3).mean(), abs=1e-12)
    s = a.summary()
    assert s["success_rate"] == 1.0 and s["final_position_error_m"]["median"] <= 0.05


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="episodes"):
        evaluate("analytic", KW, episodes=0, progress=False)
    with pytest.raises(ValueError, match="unknown policy"):
        evaluate("nope", KW, episodes=1, progress=False)
    with pytest.raises(ValueError, match="noise_px"):
        evaluate("analytic", {"noise_px": -1.0}, episodes=1, progress=False)


def test_cli_json(tmp_path, capsys):
    out = tmp_path / "sub" / "out.json"
    rc = cli.main(["evaluate", "--policy", "analytic", "--scene", "paper", "--episodes", "2", "--noise-px", "0.3",
                   "--dropout", "0.1", "--seed", "0", "--num-envs", "2", "--max-steps", "50", "--json", str(out),
                   "--no-progress"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "success rate" in text and "final position err" in text and "time to success" in text
    data = json.loads(out.read_text())
    assert data["summary"]["episodes"] == 2 and len(data["episodes"]) == 2
    assert data["env_kwargs"]["dropout"] == 0.1
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".tmp-")]


@pytest.mark.parametrize("argv, msg", [
    (["--episodes", "0"], "expected an integer >= 1, got '0'"),
    (["--dropout", "1.5"], "in [0.0, 1.0]"),
    (["--policy", "magic"], "--policy 'magic': choose one of analytic"),
    (["--noise-px", "abc"], "expected a number"),
    (["--noise-px", "150"], "in [0.0, 100.0]"),  # the config's own range (field spec), not any value >= 0
])
def test_cli_bad_args(argv, msg, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["evaluate", *argv])
    assert exc.value.code == 2
    assert msg in capsys.readouterr().err
