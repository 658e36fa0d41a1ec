"""The one policy registry (vservo_gym.policies.registry) and every policy's from_env (issue 18, item 5;
defect 2: make_policy("analytic", env) ignored the env's acceleration limits)."""
import gymnasium as gym
import numpy as np
import pytest

import vservo_gym  # noqa: F401  (registers the envs)
from vservo_gym.sim.kinematics import RobotLimits
from vservo_gym.tools.evaluation import make_policy

FAST = RobotLimits(v_max=0.5, w_max=0.8, a_v_max=2.0, a_w_max=5.0)
V0 = "vservo/Parking-v0"  #: an id 0.5.0 has too (the limits do not depend on the success rule)


def _vector(n=2, env_id="vservo/Parking-v1", **kw):
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw).unwrapped


@pytest.mark.filterwarnings("ignore:.*out of date:DeprecationWarning")
@pytest.mark.parametrize("vector", [False, True], ids=["single", "vector"])
def test_analytic_policy_takes_the_envs_acceleration_limits(vector):
    """Defect 2: with a_v_max=2, a_w_max=5 the policy kept its hard-coded 0.5 m/s^2 and 100 deg/s^2."""
    env = _vector(env_id=V0, limits=FAST) if vector else gym.make(V0, limits=FAST)
    pol = make_policy("analytic", env)
    assert np.asarray(pol.accel_limits).tolist() == [2.0, 5.0]
    # the command it sends from rest may change by a dt (0.1 s) per step: 0.2 m/s, not 0.05
    obs, _ = env.reset(seed=3)
    assert abs(float(np.asarray(pol.predict(obs)[0]).reshape(-1, 2)[0, 0])) > 0.05 + 1e-6
    env.close()


def test_default_limits_give_the_default_options_bit_for_bit():
    from vservo_gym.policies import AnalyticOptions

    pol = make_policy("analytic", gym.make("vservo/Parking-v1"))
    assert pol.options == AnalyticOptions()
    assert pol.accel_limits.tobytes() == np.asarray(AnalyticOptions().accel_limits, float).tobytes()


def test_from_env_settings_that_switch_the_limit_off_stay_off():
    from vservo_gym.policies import AnalyticPolicy

    env = gym.make("vservo/Parking-v1", limits=FAST)
    assert AnalyticPolicy.from_env(env, paper_plain=True).accel_limits is None
    assert AnalyticPolicy.from_env(env, accel_limits=None).accel_limits is None
    assert AnalyticPolicy.from_env(env, accel_limits=(1.0, 1.0)).accel_limits.tolist() == [1.0, 1.0]
    free = gym.make("vservo/Parking-v1", limits=RobotLimits(a_v_max=np.inf, a_w_max=3.0))
    assert AnalyticPolicy.from_env(free).accel_limits.tolist() == [1e3, 3.0]  # inf: the field's bound


@pytest.mark.parametrize("name", ["analytic", "oracle", "pbvs", "planner", "planner_oracle", "zero", "random"])
def test_every_policy_reads_dt_and_the_action_space_of_the_env(name):
    env = _vector(dt=0.05, limits=FAST)
    pol = make_policy(name, env)
    if hasattr(pol, "dt"):
        assert pol.dt == 0.05 and pol.high.tolist() == [0.5, pytest.approx(0.8)]
    if hasattr(pol, "lim"):  # the planners' rollouts apply the robot's limits
        assert pol.lim.tolist() == [0.5, pytest.approx(0.8), 2.0, 5.0]
    obs, _ = env.reset(seed=0)
    a, _ = pol.predict(obs, episode_start=np.ones(2, bool))
    assert a.shape == (2, 2) and a.dtype == np.float32 and env.single_action_space.contains(a[0])
    env.close()


def test_one_list_of_names_for_every_command():
    from vservo_gym.policies import policy_names
    from vservo_gym.tools import demo, evaluation

    assert policy_names() == evaluation.POLICIES == demo.POLICIES
    assert {"analytic", "oracle", "pbvs", "planner", "planner_oracle", "random", "zero"} == set(policy_names())


def test_unknown_and_duplicate_names_are_refused_in_one_line():
    from vservo_gym.policies import register_policy

    with pytest.raises(ValueError, match=r"^unknown policy 'analytc'; choose one of \('analytic'"):
        make_policy("analytc", gym.make("vservo/Parking-v1"))
    with pytest.raises(ValueError, match="'zero' is already registered"):
        register_policy("zero", lambda env: None)
    with pytest.raises(TypeError, match="env must be a vservo Parking env"):
        make_policy("analytic", object())


def test_random_draws_as_the_action_space_sample_and_zero_fits_any_observation():
    env = gym.make("vservo/Parking-v1", observation="image")
    obs, _ = env.reset(seed=0)
    pol = make_policy("random", env, seed=7)
    space = env.action_space
    space.seed(7)
    for _ in range(3):  # the demo's stream of 0.6.1 (space.seed(seed); space.sample())
        assert pol.predict(obs)[0].tobytes() == space.sample().tobytes()
    zero = make_policy("zero", env)
    assert zero.predict(obs)[0].tolist() == [0.0, 0.0]
    batch = {k: np.stack([v, v]) for k, v in obs.items()}
    assert zero.predict(batch)[0].shape == (2, 2)
    from vservo_gym.tools.policy_env import check_fits

    check_fits(zero, env, "policy zero")  # reads no observation key: fits observation="image"


def test_the_agent_hook_is_asked_only_for_names_the_registry_lacks():
    import argparse

    from vservo_gym.tools.evaluation import agent_for

    asked = []

    class Hook:  # the shape of vservo_gym.rl.zoo.AgentPolicies
        names = staticmethod(lambda: ["my_agent"])
        known = staticmethod(lambda name: asked.append(name) or name == "my_agent")
        load = staticmethod(lambda name: f"agent {name}")

    parser = argparse.ArgumentParser()
    assert agent_for(parser, "planner", Hook) is None and asked == []
    assert agent_for(parser, "my_agent", Hook) == "agent my_agent" and asked == ["my_agent"]
