"""Behaviour cloning and DAgger of a reference policy (baselines/imitation.py)."""
from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from baselines import imitation  # noqa: E402
from vservo_gym.rl.bc import BCAgent, load_bc, make_net  # noqa: E402
from vservo_gym.rl.obs import ObsSpec  # noqa: E402

KW = dict(imitation.DEFAULT_ENV_KWARGS)
SPEC = ObsSpec.from_env_kwargs(KW, log_diff=0.01, motion=True)  # the collector's default student inputs


@pytest.fixture(scope="module")
def data():
    X, Y, _ = imitation.collect(8, 150, KW, seed=imitation.BC_SEED)
    Xv, Yv, _ = imitation.collect(4, 150, KW, seed=imitation.BC_SEED + 777)  # held-out episodes
    return X, Y, Xv, Yv


def test_bc_improves_over_untrained(data):
    X, Y, Xv, Yv = data
    spec = SPEC
    assert X.shape[1] == spec.dim and 8 * 140 <= len(X) <= 8 * 150 and Y.shape == (len(X), 2)
    assert np.abs(Y).max() <= 1.0 and np.abs(Y).max() > 0.05  # the teacher moves
    mean, std = X.mean(0), X.std(0) + 1e-3
    torch.manual_seed(0)
    untrained = BCAgent(make_net(spec.dim, (64, 64)), spec, mean, std)
    before = imitation.mse(untrained, Xv, Yv)
    net, mean, std, losses = imitation.fit(X, Y, epochs=15, hidden=(64, 64), seed=0)
    trained = BCAgent(net, spec, mean, std)
    after = imitation.mse(trained, Xv, Yv)
    assert losses[-1] < losses[0]
    # measured on held-out episodes: at least halves the action error of the untrained net
    assert after < 0.5 * before, (before, after)


def test_agent_interface_and_roundtrip(data, tmp_path):
    import gymnasium as gym

    X, Y, _, _ = data
    spec = SPEC
    net, mean, std, _ = imitation.fit(X, Y, epochs=1, hidden=(16,), seed=0)
    agent = BCAgent(net, spec, mean, std, {"hidden": [16], "env_kwargs": KW})
    path = agent.save(tmp_path / "bc.pt")
    assert path.stat().st_size < 2_000_000
    loaded = load_bc(path)
    env = gym.make("vservo/Parking-v1", **KW)
    obs, _ = env.reset(seed=20_000_000)
    a1, _ = agent.predict(obs, episode_start=True)
    a2, _ = loaded.predict(obs, episode_start=True)
    assert a1.shape == (2,) and a1.dtype == np.float32
    np.testing.assert_allclose(a1, a2, atol=1e-6)
    assert np.all(np.abs(a1) <= spec.scale + 1e-6)
    envs = gym.make_vec("vservo/Parking-v1", num_envs=3, vectorization_mode="vector_entry_point", **KW)
    bobs, _ = envs.reset(seed=20_000_000)
    ab, _ = loaded.predict(bobs, episode_start=np.ones(3, bool))
    assert ab.shape == (3, 2)
    np.testing.assert_allclose(ab[0], a2, atol=1e-6)  # env 0 of the batch = the single env, same seed


def test_student_training_inputs_are_its_evaluation_inputs_step_by_step():
    """The collector's samples are exactly what BCAgent.predict feeds its network on the same
    seeds (the student acting alone), less the terminal observations whose action the env
    ignores; every episode starts with a zero command (0.5.0 fed the ignored step's command)."""
    import gymnasium as gym

    import vservo_gym
    from vservo_gym.tools.rollout import Trace, run

    kw = {**imitation.DEFAULT_ENV_KWARGS, "max_episode_steps": 30}  # several episodes per env
    spec = ObsSpec.from_env_kwargs(kw, log_diff=0.01, motion=True)
    torch.manual_seed(0)
    student = BCAgent(make_net(spec.dim, (16,)), spec, np.zeros(spec.dim), np.ones(spec.dim))
    seed, n, steps = imitation.BC_SEED + 5, 3, 100
    X, Y, _ = imitation.collect(n, steps, kw, seed, student=student, beta=0.0)

    seen = []
    act_flat = student.act_flat
    student.act_flat = lambda flat: (seen.append(np.array(flat)), act_flat(flat))[1]
    envs = gym.make_vec(vservo_gym.ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    trace = Trace()
    student.reset()
    run(student, envs.unwrapped, [seed + i for i in range(n)], [trace], steps=steps)
    done = trace.arrays()["done"]
    terminal = np.vstack([np.zeros((1, n), bool), done[:-1]])  # the obs of call k is an episode's last
    assert done.sum() >= n  # episodes did restart
    expected = np.concatenate([f[~t] for f, t in zip(seen, terminal)])
    np.testing.assert_array_equal(X, expected)
    assert len(X) == len(Y) == n * steps - int(done[:-1].sum())
    # the first call of every episode (after the ignored reset step) sees a zero command
    starts = np.vstack([np.ones((1, n), bool), terminal[:-1]])
    cmd = slice(9 * spec.n_features, 9 * spec.n_features + 2)
    first = np.concatenate([f[s] for f, s in zip(seen, starts)])
    assert len(first) > n and np.all(first[:, cmd] == 0.0)


class _ConstantStudent:
    """A student that always asks for the same normalized action."""

    def __init__(self, spec: ObsSpec, action) -> None:
        self.spec, self.clock, self.action = spec, False, np.asarray(action, np.float32)

    def act_flat(self, flat: np.ndarray) -> np.ndarray:
        return np.broadcast_to(self.action, (len(flat), 2)).copy()


@pytest.mark.parametrize("teacher", ["planner", "analytic"])
def test_teacher_filters_see_the_command_the_student_applied(teacher):
    """Where the student drives, the teacher's odometry (its filters' ``u_prev``) is the command
    the robot applied, not the teacher's own (which was never executed)."""
    import gymnasium as gym

    import vservo_gym
    from vservo_gym.rl.obs import AgentInputs
    from vservo_gym.tools.evaluation import make_policy
    from vservo_gym.tools.rollout import run

    kw = imitation.DEFAULT_ENV_KWARGS
    envs = gym.make_vec(vservo_gym.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", **kw)
    spec = ObsSpec.from_env_kwargs(kw, log_diff=0.01, motion=True)
    student = _ConstantStudent(spec, [-0.6, 0.3])
    dagger = imitation._DAgger(make_policy(teacher, envs.unwrapped), student, 0.0, AgentInputs(spec, 3),
                               np.random.default_rng(0))
    run(dagger, envs.unwrapped, [40, 41, 42], [dagger], steps=15)
    applied = dagger.inputs.command.command
    assert np.all(applied[:, 0] < -0.3)  # the student reversed; the teachers never asked for that
    np.testing.assert_array_equal(dagger.teacher.u_prev, applied)
    envs.close()


@pytest.mark.parametrize("betas, dagger", [("0.5,2", 2), ("0.5", 2), ("a,b", 2)])
def test_bad_betas_refused_before_any_data(betas, dagger, capsys):
    with pytest.raises(SystemExit):
        imitation.main(["--out", "/tmp/never.pt", "--dagger", str(dagger), "--betas", betas])
    err = capsys.readouterr().err
    assert "--betas" in err and "one per --dagger round" in err


def test_compand_gives_small_actions_relative_precision_and_roundtrips(data, tmp_path):
    import dataclasses

    from vservo_gym.rl.bc import compand, expand

    a = np.concatenate([np.linspace(-1, 1, 201), [1e-4, -3e-3]]).astype(np.float32)
    np.testing.assert_allclose(expand(compand(a, 0.02), 0.02), a, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(compand(a, 0.0), a)
    # an output error of 0.05 moves a 0.05 action by < 40 %, where the plain fit moves it by 100 %
    y = compand(np.float32(0.05), 0.02)
    assert abs(expand(y - 0.05, 0.02) - 0.05) < 0.4 * 0.05
    X, Y, _, _ = data
    spec = dataclasses.replace(SPEC, state=False)
    net, mean, std, _ = imitation.fit(X, compand(Y, 0.02), epochs=1, hidden=(16,), seed=0)
    agent = BCAgent(net, spec, mean, std, {"hidden": [16]}, compand=0.02)
    loaded = load_bc(agent.save(tmp_path / "c.pt"))
    assert loaded.compand == pytest.approx(0.02)
    np.testing.assert_array_equal(loaded.act_flat(X[:50]), agent.act_flat(X[:50]))
    assert not np.array_equal(BCAgent(net, spec, mean, std).act_flat(X[:50]), agent.act_flat(X[:50]))
    with pytest.raises(ValueError, match="compand"):
        BCAgent(net, spec, mean, std, compand=2.0)
    bad = torch.load(str(tmp_path / "c.pt"), weights_only=True)
    bad["compand"] = float("nan")
    torch.save(bad, str(tmp_path / "bad.pt"))
    with pytest.raises(ValueError, match="compand"):
        load_bc(tmp_path / "bad.pt")
