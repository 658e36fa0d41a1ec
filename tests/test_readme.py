"""The README's two set-up commands stay true: CI runs the test command verbatim."""
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _bash_blocks(text: str) -> list[str]:
    blocks, inside, cur = [], False, []
    for line in text.splitlines():
        if line.strip() == "```bash":
            inside, cur = True, []
        elif inside and line.strip() == "```":
            inside = False
            blocks.append("\n".join(cur).strip())
        elif inside:
            cur.append(line)
    return blocks


def test_readme_has_exactly_two_setup_commands_and_ci_runs_the_test_one():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Set-up: two commands", 1)[1].split("\n## ", 1)[0]
    blocks = _bash_blocks(section)
    assert len(blocks) == 2, blocks
    main_job, tests = blocks
    assert "pytest" in tests and "torch==2.13.0" in tests
    assert "vservo-gym" in main_job
    ci = (ROOT / ".ci" / "run").read_text()
    assert tests in ci.splitlines()


def test_main_job_commands_exist():
    from vservo_gym.cli import RL_COMMANDS
    from vservo_gym.tools.cli import COMMANDS

    COMMANDS = {**COMMANDS, **RL_COMMANDS}

    text = (ROOT / "README.md").read_text()
    main_job = _bash_blocks(text.split("## Set-up: two commands", 1)[1])[0]
    for part in main_job.split("&&"):
        words = part.split()
        if words and words[0].endswith("vservo-gym"):
            assert words[1] in COMMANDS


def test_quick_start_snippet_runs(capsys):
    text = (ROOT / "README.md").read_text()
    snippet = text.split("## Quick start", 1)[1].split("```python", 1)[1].split("```", 1)[0]
    exec(compile(snippet, "README quick start", "exec"), {})
    success, pos_err, head_err = capsys.readouterr().out.split()
    assert success == "True" and float(pos_err) <= 0.05


def test_parameter_table_lists_every_config_field_with_its_default():
    import dataclasses
    import re

    from vservo_gym.sim import ParkingConfig
    from vservo_gym.sim.kinematics import RobotLimits

    rows = {}
    for line in (ROOT / "README.md").read_text().splitlines():
        m = re.match(r"\| (`[^|]+`) \| ([^|]+) \|", line)
        if m:
            names = re.findall(r"`([a-z_]+)`", m.group(1))
            values = re.findall(r"`([^`]+)`", m.group(2))
            rows.update({n: values[i] if i < len(values) else None for i, n in enumerate(names)})
    from vservo_gym.envs.observation import ObservationConfig

    cfg, lim, obs = ParkingConfig(), RobotLimits(), ObservationConfig()
    defaults = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.name != "limits"}
    defaults.update({f.name: getattr(obs, f.name) for f in dataclasses.fields(obs)})
    defaults.update({f.name: getattr(lim, f.name) for f in dataclasses.fields(lim)})
    for name, value in defaults.items():
        assert name in rows, f"README parameter table lacks {name}"
        shown = rows[name]
        if isinstance(value, float):
            assert abs(float(shown) - value) <= 1e-3 * max(1.0, abs(value)), (name, shown, value)
        elif isinstance(value, (bool, int, str, tuple)) or value is None:
            assert shown in (repr(value), f'"{value}"', str(value)), (name, shown, value)


def test_sb3_snippet_runs_with_a_tiny_budget(capsys):
    """The README's SB3 example, as written except for its budgets."""
    import pytest

    pytest.importorskip("stable_baselines3")
    text = (ROOT / "README.md").read_text()
    snippet = text.split("## Quick start", 1)[1].split("```python", 2)[2].split("```", 1)[0]
    assert "SB3VecEnv" in snippet and "evaluate_policy" in snippet
    for big, small in (("200_000", "128"), ("n_eval_episodes=100", "n_eval_episodes=2"), ("num_envs=64", "num_envs=4"),
                       ("batch_size=2048", "batch_size=64"), ("n_steps=256", "n_steps=16")):
        assert big in snippet
        snippet = snippet.replace(big, small)
    exec(compile(snippet, "README SB3 example", "exec"), {})
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and all(line.startswith("(") for line in lines)
