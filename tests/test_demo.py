"""Tests of the ``vservo-gym demo`` command (vservo_gym.tools.demo.main)."""
from __future__ import annotations

import json
import os

import cv2
import gymnasium as gym
import pytest

from vservo_gym.tools import demo  # our own module: a broken import must fail, not skip


def _expected_shape():
    import vservo_gym  # noqa: F401
    from vservo_gym.envs.rendering import frame_shape

    env = gym.make("vservo/Parking-v1", render_mode="rgb_array")
    try:
        env.reset(seed=0)
        return frame_shape(env.unwrapped.sim.camera), env.unwrapped.render().shape
    finally:
        env.close()


@pytest.mark.parametrize("policy", ["zero", "random"])
def test_demo_writes_pngs(tmp_path, capsys, policy):
    out = tmp_path / "demo"
    rc = demo.main(["--policy", policy, "--steps", "30", "--every", "10", "--seed", "3", "--out", str(out)])
    assert rc == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert "success=" in line and "steps=" in line and "position_error=" in line

    names = sorted(os.listdir(out))
    assert [n for n in names if n.startswith(".tmp")] == []           # no temp leftovers
    pngs = [n for n in names if n.endswith(".png")]
    assert {"frame_00000.png", "frame_00010.png", "frame_00020.png", "frame_00030.png", "final.png"} <= set(pngs)
    shape, rendered = _expected_shape()
    assert tuple(rendered) == tuple(shape)
    for n in pngs:
        img = cv2.imread(str(out / n))
        assert img is not None, n
        assert img.shape == tuple(shape), n

    summary = json.loads((out / "summary.json").read_text())
    assert summary["policy"] == policy and summary["steps"] <= 30
    assert set(summary["files"]) == set(pngs)


def test_demo_zero_policy_does_not_move(tmp_path, capsys):
    out = tmp_path / "z"
    assert demo.main(["--policy", "zero", "--steps", "5", "--out", str(out), "--noise-px", "0"]) == 0
    first, last = cv2.imread(str(out / "frame_00000.png")), cv2.imread(str(out / "final.png"))
    w = first.shape[1] - 420
    # the robot stays put, so the map shows the same picture; only the text (time) differs
    assert (first[:, w:] == last[:, w:]).all()


@pytest.mark.parametrize("extra, message", [
    (["--steps", "0"], "--steps and --every must be >= 1"),
    (["--seed", "-1"], "--seed must be >= 0"),
    (["--policy", "nonsense"], "--policy 'nonsense': choose one of analytic"),
])
def test_demo_bad_arguments_exit_2_with_a_message(tmp_path, capsys, extra, message):
    with pytest.raises(SystemExit) as exc:
        demo.main(["--policy", "zero", "--out", str(tmp_path), *extra])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_demo_out_that_is_a_file_is_refused_before_any_work(tmp_path, capsys):
    existing = tmp_path / "taken.txt"
    existing.write_text("keep me")
    with pytest.raises(SystemExit) as exc:
        demo.main(["--policy", "zero", "--steps", "3", "--out", str(existing)])
    assert exc.value.code == 2 and "is not a folder" in capsys.readouterr().err
    assert existing.read_text() == "keep me"


def test_demo_policy_that_cannot_read_the_observation_is_refused(tmp_path, capsys):
    # the policies come from the one registry (vservo_gym.policies, imported plainly); a policy that
    # cannot read the chosen observation is refused before the episode
    rc = demo.main(["--policy", "planner", "--observation", "image", "--steps", "3", "--out", str(tmp_path / "a")])
    assert rc == 2
    assert "policy planner reads the observation keys" in capsys.readouterr().err


def test_demo_video(tmp_path, capsys):
    pytest.importorskip("moviepy")
    out = tmp_path / "v"
    rc = demo.main(["--policy", "zero", "--steps", "12", "--video", "--out", str(out)])
    assert rc == 0
    names = os.listdir(out)
    mp4 = [n for n in names if n.endswith(".mp4")]
    assert mp4 == ["paper_zero_seed0.mp4"] and (out / mp4[0]).stat().st_size > 1000
    assert not [n for n in names if n.startswith(".tmp")]
    assert "final.png" in names
