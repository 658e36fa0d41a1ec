"""One agent-input object (issue 18, item 1): training (the SB3 VecEnv), the single-env wrapper,
evaluation (the zoo Agent's and the BC agent's ``predict``) and the imitation collector feed an
agent the same inputs, step by step and across episode boundaries (autoreset).

Every consumer runs the same episodes with the same deterministic policy ``_act`` of the inputs
(a fixed small linear map; the trajectories agree as long as the inputs do), and the inputs it
saw are recorded: where they were built with a second tracker, a clock or a normalisation of
their own, the sequences would part."""
import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch  # noqa: E402

from vservo_gym.rl.bc import BCAgent  # noqa: E402
from vservo_gym.rl.obs import ObsSpec, ParkingRLWrapper  # noqa: E402
from vservo_gym.rl.sb3 import SB3VecEnv  # noqa: E402
from vservo_gym.rl.zoo import Agent  # noqa: E402
from vservo_gym.tools.rollout import Recorder, run  # noqa: E402

ENV_ID = "vservo/Parking-v1"
KW = {"scene": "random", "n_features": 4, "noise_px": 0.3, "dropout": 0.2, "max_episode_steps": 12}
SEED, DECISIONS = 7, 40  # >= 3 episodes of <= 12 steps
SPEC = ObsSpec.from_env_kwargs(KW, command=True, log_diff=0.01, motion=True)
_W = np.random.default_rng(0).normal(0.0, 0.3, (SPEC.dim, 2)).astype(np.float32)


def _act(flat: np.ndarray) -> np.ndarray:
    """The policy every consumer executes: normalized actions in [-1, 1]^2 of the inputs (B, dim)."""
    return np.tanh(np.asarray(flat, np.float32) @ _W + np.float32([0.4, 0.2])).astype(np.float32)


class _Seen:
    """What a consumer fed its agent: the decision inputs in order, and the episode ends."""

    def __init__(self) -> None:
        self.inputs: list[np.ndarray] = []
        self.ends: list[int] = []  # number of decisions before each episode end

    def array(self) -> np.ndarray:
        return np.stack(self.inputs[:DECISIONS])


def _sb3_vecenv() -> tuple[_Seen, list[np.ndarray]]:
    venv, seen, terminal = SB3VecEnv(1, SPEC, ENV_ID, **KW), _Seen(), []
    venv.seed(SEED)
    flat = venv.reset()
    while len(seen.inputs) < DECISIONS:
        seen.inputs.append(flat[0])
        flat, _, done, infos = venv.step(_act(flat))
        if done[0]:
            seen.ends.append(len(seen.inputs))
            terminal.append(infos[0]["terminal_observation"])
    venv.close()
    return seen, terminal


def _wrapper() -> tuple[_Seen, list[np.ndarray]]:
    env, seen, terminal = ParkingRLWrapper(gym.make(ENV_ID, **KW), SPEC), _Seen(), []
    flat, _ = env.reset(seed=SEED)
    while len(seen.inputs) < DECISIONS:
        seen.inputs.append(flat)
        flat, _, term, trunc, _ = env.step(_act(flat[None])[0])
        if term or trunc:
            seen.ends.append(len(seen.inputs))
            terminal.append(flat)
            flat, _ = env.reset()  # the next episode of the same env, as the vector env's autoreset
    env.close()
    return seen, terminal


class _Ends(Recorder):
    """Marks each episode end in the policy's list of calls (``"end"`` after the step that ended it)."""

    def __init__(self, calls: list) -> None:
        self.calls = calls

    def on_step(self, envs, obs, action, reward, terminated, truncated, info, live) -> None:
        if (terminated | truncated)[0]:
            self.calls.append("end")


def _split(calls: list, same_step: bool) -> tuple[_Seen, list[np.ndarray]]:
    """Decision inputs and terminal inputs of a policy's calls (arrays) and the episode ends ("end")."""
    seen, terminal, after_end = _Seen(), [], False
    for c in calls:
        if isinstance(c, str):
            seen.ends.append(len(seen.inputs))
            after_end = not same_step
        elif after_end:  # next-step autoreset: this call saw the episode's last observation
            terminal.append(c)
            after_end = False
        else:
            seen.inputs.append(c)
    return seen, terminal


def _rollout(policy, calls: list, same_step: bool) -> tuple[_Seen, list[np.ndarray]]:
    mode = "same_step" if same_step else "next_step"
    envs = gym.make_vec(ENV_ID, num_envs=1, vectorization_mode="vector_entry_point", autoreset_mode=mode, **KW)
    run(policy, envs.unwrapped, [SEED], [_Ends(calls)], steps=DECISIONS + 8)
    envs.close()
    return _split(calls, same_step)


class _RecordingModel:
    """An SB3 model's ``predict`` that records its input and acts with ``_act``."""

    def __init__(self, calls: list) -> None:
        self.calls = calls

    def predict(self, flat, deterministic=True):
        self.calls.append(np.asarray(flat)[0].copy())
        return _act(flat), None


class _RecordingNet(torch.nn.Module):
    """A BC network that records its (normalized: mean 0, std 1, so unchanged) input and acts with ``_act``."""

    def __init__(self, calls: list) -> None:
        super().__init__()
        self.calls = calls

    def forward(self, x):
        self.calls.append(x.numpy()[0].copy())
        return torch.as_tensor(_act(x.numpy()))


def _zoo_agent() -> tuple[_Seen, list[np.ndarray]]:
    calls: list = []
    return _rollout(Agent(_RecordingModel(calls), SPEC), calls, same_step=False)


def _bc_agent(calls: list | None = None) -> BCAgent:
    return BCAgent(_RecordingNet(calls if calls is not None else []), SPEC, np.zeros(SPEC.dim), np.ones(SPEC.dim))


def _bc_predict() -> tuple[_Seen, list[np.ndarray]]:
    calls: list = []
    return _rollout(_bc_agent(calls), calls, same_step=True)


def _imitation_collector() -> _Seen:
    from baselines import imitation

    calls: list = []
    # beta = 0: the student acts (the teacher only labels), so the collector drives the episodes with _act
    X, _, stats = imitation.collect(1, DECISIONS + 8, KW, SEED, student=_bc_agent(calls), beta=0.0, teacher="analytic")
    seen = _Seen()
    seen.inputs = list(X)
    assert stats["episodes_finished"] >= 3
    return seen


@pytest.fixture(scope="module")
def consumers():
    return {"SB3VecEnv": _sb3_vecenv(), "ParkingRLWrapper": _wrapper(), "zoo.Agent": _zoo_agent(), "BCAgent": _bc_predict()}


def test_every_consumer_feeds_the_same_inputs_across_episode_boundaries(consumers):
    ref, ref_terminal = consumers["SB3VecEnv"]
    assert len([e for e in ref.ends if e < DECISIONS]) >= 3, ref.ends  # the comparison crosses autoresets
    assert np.abs(ref.array()[:, -6:-4]).max() > 0  # the command inputs are live, not zeros
    for name, (seen, terminal) in consumers.items():
        assert seen.ends[:3] == ref.ends[:3], (name, seen.ends)
        got = seen.array()
        assert got.shape == ref.array().shape, name
        bad = np.flatnonzero((got != ref.array()).any(axis=1))
        assert not bad.size, f"{name}: inputs differ from the training VecEnv's from decision {bad[0]} on (episode ends {ref.ends})"
        if name != "BCAgent":  # under same-step autoreset a predict never sees an episode's last observation
            assert np.array_equal(np.stack(terminal[:3]), np.stack(ref_terminal[:3])), f"{name}: terminal inputs differ"


def test_the_imitation_collector_records_the_inputs_its_student_sees(consumers):
    ref, _ = consumers["SB3VecEnv"]
    seen = _imitation_collector()
    got = seen.array()
    bad = np.flatnonzero((got != ref.array()).any(axis=1))
    assert got.shape == ref.array().shape and not bad.size, f"collector: inputs differ from decision {bad[:1]} on"


def test_evaluation_normalizes_the_inputs_as_training_does():
    """The one normalisation: a loaded agent applies its sidecar's statistics exactly as the
    training ``VecNormalize`` applied them (bit for bit, clipping included)."""
    from stable_baselines3.common.vec_env import VecNormalize

    rng = np.random.default_rng(1)
    rms = {"mean": rng.normal(0, 1, SPEC.dim), "var": rng.uniform(0, 4, SPEC.dim) ** 2, "epsilon": 1e-8, "clip_obs": 5.0}
    vn = VecNormalize(SB3VecEnv(1, SPEC, ENV_ID, **KW), training=False, norm_obs=True, norm_reward=False, clip_obs=5.0, epsilon=1e-8)
    vn.obs_rms.mean, vn.obs_rms.var = rms["mean"].copy(), rms["var"].copy()
    x = (rng.normal(0, 3, (500, SPEC.dim))).astype(np.float32)
    got, want = Agent(None, SPEC, rms).normalize(x), vn.normalize_obs(x)
    assert got.dtype == want.dtype == np.float32 and np.array_equal(got, want) and (np.abs(want) == 5.0).any()
    vn.close()
