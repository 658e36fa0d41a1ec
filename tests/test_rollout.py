"""The one rollout runner (vservo_gym.tools.rollout) and the regressions it fixed."""
import gymnasium as gym
import numpy as np
import pytest

import vservo_gym  # noqa: F401
from vservo_gym.tools import rollout
from vservo_gym.policies import AnalyticPolicy, OraclePolicy

RANDOM = dict(scene="random", n_features=4, noise_px=0.3)


def _single_env_actions(seed, steps, kwargs, max_episode_steps):
    """Reference: the teacher on one single env, episode_start True exactly at each
    episode's first observation, as SB3's evaluate_policy does for one env."""
    env = gym.make("vservo/Parking-v1", max_episode_steps=max_episode_steps, **kwargs)
    pol = AnalyticPolicy(dt=env.unwrapped.config.dt, action_space=env.action_space)
    obs, _ = env.reset(seed=seed)
    start, out = True, []
    while len(out) < steps:
        a, _ = pol.predict(obs, episode_start=start)
        out.append(np.asarray(a, np.float64))
        obs, _, term, trunc, _ = env.step(a)
        start = term or trunc
        if start:
            obs, _ = env.reset()
    return np.array(out)


@pytest.mark.parametrize("mode", ["next_step", "same_step"])
def test_runner_episode_starts_match_single_envs(mode):
    """Under both autoreset modes the runner gives a stateful policy, env by env, the
    actions it chooses on a single env; under NEXT_STEP the reset steps (whose action
    the env ignores) are left out of the comparison."""
    B, T, seed, H = 4, 120, 5, 40
    envs = gym.make_vec("vservo/Parking-v1", num_envs=B, max_episode_steps=H, autoreset_mode=mode, **RANDOM).unwrapped
    pol = AnalyticPolicy(dt=envs.config.dt, action_space=envs.single_action_space)
    trace = rollout.Trace()
    rollout.run(pol, envs, [seed + i for i in range(B)], [trace], steps=T)
    tr = trace.arrays()
    done = tr["done"]
    for i in range(B):
        keep = np.ones(T, bool)
        if mode == "next_step":
            keep[1:] = ~done[:-1, i]  # the step after a done is the reset step
        acts = tr["action"][keep, i]
        ref = _single_env_actions(seed + i, len(acts), RANDOM, H)
        np.testing.assert_allclose(acts, ref.astype(np.float32), atol=1e-6, err_msg=f"env {i}")
    assert done.sum() >= B  # the comparison went through episode ends


def test_imitation_teacher_labels_match_single_envs():
    """Regression: imitation.collect passed episode_start = done under NEXT_STEP, and
    the teacher's labels differed by up to 1.06 from its own single-env actions."""
    pytest.importorskip("torch")  # the collector's agents need the rl extra; our own module is imported plainly
    from baselines import imitation
    from vservo_gym.rl.obs import ObsSpec

    B, T, seed = 4, 120, 3
    kw = {**imitation.DEFAULT_ENV_KWARGS, **RANDOM, "max_episode_steps": 40}
    _, Y, stats = imitation.collect(B, T, kw, seed=seed, teacher="analytic")
    assert stats["episodes_finished"] >= B  # the comparison goes through episode ends
    spec = ObsSpec.from_env_kwargs(kw)
    trace = rollout.Trace()
    envs = gym.make_vec("vservo/Parking-v1", num_envs=B, **kw).unwrapped
    rollout.run(AnalyticPolicy(dt=spec.dt, action_space=envs.single_action_space), envs,
                [seed + i for i in range(B)], [trace], steps=T)
    done = trace.arrays()["done"]
    # the collector keeps the calls whose observation is not an episode's last (its action is ignored)
    keep_all = np.vstack([np.ones((1, B), bool), ~done[:-1]])
    full = np.zeros((T, B, 2))
    full[keep_all] = Y * spec.scale  # the samples are in call order, env by env within a call
    Y = full
    for i in range(B):
        keep = keep_all[:, i]
        single_kw = {k: v for k, v in kw.items() if k != "max_episode_steps"}
        ref = np.clip(_single_env_actions(seed + i, int(keep.sum()), single_kw, 40), -spec.scale, spec.scale)
        np.testing.assert_allclose(Y[keep, i], ref, atol=1e-5, err_msg=f"env {i}")


@pytest.mark.parametrize("vector", [False, True])
def test_oracle_and_precision_use_the_env_dt(vector):
    """Regression: OraclePolicy.from_env and the precision study read ``env.dt``, which no
    env has, and integrated at 0.1 s whatever the env's dt."""
    kw = dict(scene="paper", dt=0.05)
    env = gym.make_vec("vservo/Parking-v1", num_envs=2, **kw) if vector else gym.make("vservo/Parking-v1", **kw)
    assert OraclePolicy.from_env(env).dt == 0.05
    from vservo_gym.tools.evaluation import make_policy

    assert make_policy("analytic", env).dt == 0.05


def test_precision_study_clock_follows_dt():
    from vservo_gym.tools.precision import run_precision_batch

    out = run_precision_batch(n=2, steps=30, noise_px=0.0, dt=0.05, pos_tol=10.0, head_tol_deg=90.0)
    np.testing.assert_allclose(out["converged_time"], 0.05)  # inside the loose tolerances from the first step


def test_episode_metrics_stop_at_the_first_episode():
    envs = gym.make_vec("vservo/Parking-v1", num_envs=3, max_episode_steps=7, scene="paper").unwrapped
    m = rollout.EpisodeMetrics()

    class Still:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((3, 2), np.float32), None

    rollout.run(Still(), envs, [0, 1, 2], [m])
    assert [r["steps"] for r in m.records] == [7, 7, 7] and all(r["truncated"] for r in m.records)
    with pytest.raises(ValueError, match="one seed per env"):
        rollout.run(Still(), envs, [0, 1], [m])


def test_non_finite_policy_action_is_refused():
    envs = gym.make_vec("vservo/Parking-v1", num_envs=2).unwrapped

    class Bad:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.full((2, 2), np.nan, np.float32), None

    with pytest.raises(ValueError, match="non-finite action"):
        rollout.run(Bad(), envs, [0, 1], steps=3)
