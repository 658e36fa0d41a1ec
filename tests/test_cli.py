"""The ``vservo-gym`` entry point: usage, --version, exit codes."""
import pytest

import vservo_gym
from vservo_gym import cli as root_cli
from vservo_gym.tools import cli

ALL_COMMANDS = {**cli.COMMANDS, **root_cli.RL_COMMANDS}


def test_version(capsys):
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"vservo-gym {vservo_gym.__version__}"


def test_bare_command_is_an_error_with_usage(capsys):
    assert cli.main([]) == 2
    err = capsys.readouterr().err
    assert "usage: vservo-gym" in err and "a command is required" in err


def test_help_lists_every_command(capsys):
    assert root_cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert all(f"  {name} " in out for name in ALL_COMMANDS) and "compare" in ALL_COMMANDS


def test_unknown_command(capsys):
    assert cli.main(["nope"]) == 2
    assert "unknown command 'nope'" in capsys.readouterr().err


@pytest.mark.parametrize("command", sorted(ALL_COMMANDS))
def test_every_option_has_help_text(command):
    import importlib

    parser = importlib.import_module(ALL_COMMANDS[command][0]).build_parser()
    missing = [a.option_strings or a.dest for a in parser._actions if not a.help and a.dest != "help"]
    assert not missing, f"{command}: options without help: {missing}"


def test_evaluate_takes_an_agent_file_on_its_own_env_and_the_test_seeds(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    import json

    from vservo_gym import cli as root_cli

    from pathlib import Path

    agent = str(Path(__file__).resolve().parents[1] / "baselines" / "candidates" / "ppo_park.zip")
    out = tmp_path / "ppo.json"
    assert root_cli.main(["evaluate", "--policy", agent, "--episodes", "4", "--no-progress", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["policy"] == agent and res["env_kwargs"]["scene"] == "random" and res["seed"] == 20_000_000
    captured = capsys.readouterr()
    assert f"policy {agent} on vservo/Parking-v1 (scene=random" in captured.out and res["summary"]["version"] == 1
    assert "warning" not in captured.err


def test_an_agent_trained_on_v0_is_evaluated_on_v1_with_a_warning(capsys):
    pytest.importorskip("stable_baselines3")
    from pathlib import Path

    from vservo_gym import cli as root_cli

    # the v0 agent of 0.5.0, kept as a training input
    v0_agent = str(Path(__file__).resolve().parents[1] / "baselines" / "init" / "ppo_motion.zip")
    assert root_cli.main(["evaluate", "--policy", v0_agent, "--episodes", "2", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "on vservo/Parking-v1" in captured.out
    assert "warning: agent ppo_motion was trained on v0" in captured.err and "evaluated on v1" in captured.err
    assert len(captured.err.strip().splitlines()) == 1  # one line
    assert root_cli.main(["evaluate", "--policy", v0_agent, "--episodes", "2", "--no-progress", "--env-version", "0"]) == 0
    captured = capsys.readouterr()
    assert "on vservo/Parking-v0" in captured.out and "warning" not in captured.err


def test_evaluate_agent_by_path_and_unknown_names(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    import shutil

    from vservo_gym import cli as root_cli
    from pathlib import Path

    candidates = Path(__file__).resolve().parents[1] / "baselines" / "candidates"
    for ext in (".zip", ".json"):
        shutil.copy(candidates / f"ppo_park{ext}", tmp_path / f"mine{ext}")
    assert root_cli.main(["evaluate", "--policy", str(tmp_path / "mine.zip"), "--episodes", "2", "--no-progress"]) == 0
    with pytest.raises(SystemExit) as exc:
        root_cli.main(["evaluate", "--policy", "nope"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "choose one of analytic" in err and "planner" in err


def test_one_set_of_policy_names_and_timeouts_are_a_failure_kind(capsys):
    from vservo_gym.tools import demo, evaluation

    assert demo.POLICIES == evaluation.POLICIES
    res = evaluation.evaluate("zero", {"scene": "paper"}, episodes=2, progress=False, max_episode_steps=5)
    assert res.summary()["failures"] == {"timeout": 2}


def test_baselines_command_lines_have_help_for_every_option():
    pytest.importorskip("stable_baselines3")
    import argparse

    from baselines import curves, imitation, notebook, sweep, train
    from vservo_gym.rl.compare import study

    parsers = []
    real_parse = argparse.ArgumentParser.parse_args

    def capture(self, args=None, namespace=None):
        parsers.append(self)
        raise SystemExit(0)

    argparse.ArgumentParser.parse_args = capture
    try:
        for main in (study.main, train.parse_args, sweep.main, imitation.main, curves.main, notebook.main):
            with pytest.raises(SystemExit):
                main([])
    finally:
        argparse.ArgumentParser.parse_args = real_parse
    for parser in parsers:
        missing = [a.option_strings or a.dest for a in parser._actions if not a.help and a.dest != "help"]
        assert not missing, f"{parser.prog}: options without help: {missing}"
