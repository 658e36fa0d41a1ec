"""Behaviour cloning (and DAgger) of a reference policy into a small MLP agent.

The student sees only what the RL agents see (:class:`vservo_gym.rl.obs.ObsSpec`: the
current and desired image, visibility, their masked difference, optionally its log-scaled
copy, the robot's own last command and the paper's motion estimate; no privileged state) and
outputs ``(v/v_max, w/w_max)`` through a tanh.  The teacher is a reference policy by name
(:func:`vservo_gym.tools.evaluation.make_policy`): ``planner`` (the visibility-aware planner on
the motion estimate, the default), ``planner_oracle`` (the same planner on the true state: a
privileged teacher, as in "learning by cheating"; the student still sees only images) or
``analytic`` (the paper's estimator and controller), run
on the native vector env of ``vservo/Parking-v1`` (parked success).

* **BC**: roll the teacher out (``--envs`` envs x ``--steps`` steps, autoreset), record
  ``(inputs, teacher action)``, fit by MSE.
* **DAgger** (``--dagger R`` rounds): roll the *student* out (with probability ``beta``
  per step the teacher's action is executed instead, ``beta`` halving each round), label
  every visited observation with the teacher's action, aggregate and refit.  The teacher
  is stateful (filters, estimate, latched stop): it is stepped on the same observation stream
  as the student, so its labels are what it would do having seen that history.

The student's inputs come from :class:`vservo_gym.rl.obs.AgentInputs`, the object its
``predict`` uses at evaluation, driven by the rollout runner's ``episode_start`` flags, so
the training inputs are the evaluation inputs step by step (tested).  Under Gymnasium's
next-step autoreset the observation returned with ``done`` is the episode's last; the next
action is ignored by the env, so that observation is not a sample.

Training seeds: the data envs are reset with seeds from :data:`BC_SEED` (1,000,000 + ...),
disjoint from the test seeds (20,000,000 + k) and the validation seeds (10,000,000 + k).

``python -m baselines.imitation --out vservo_gym/rl/agents/dagger_planner.pt`` writes a ``.pt``
of ~100 kB that :func:`vservo_gym.rl.bc.load_bc` (and ``vservo-gym evaluate``/``compare``, which pick up
``vservo_gym/rl/agents/*.pt``) loads as an agent with SB3's ``predict`` on raw observations.

``--clock`` also feeds the student the episode clock ``t / 100 s`` (the analytic teacher's
law (49)/(52) is time-varying, which a memoryless policy on the image cannot reproduce).
"""
from __future__ import annotations

import argparse
import dataclasses
import time
from typing import Any, Sequence

import numpy as np

import gymnasium as gym
import vservo_gym  # noqa: F401
from vservo_gym.envs.benchmark import BENCHMARK
from vservo_gym.sim import ParkingConfig
from vservo_gym.tools.argtypes import float_in, nonneg_int, positive_int, spec_float
from vservo_gym.tools.outputs import check_writable
from vservo_gym.vision import checks
from vservo_gym.tools.rollout import Recorder, run

from vservo_gym.rl.bc import BCAgent, compand, make_net
from vservo_gym.rl.obs import AgentInputs, ObsSpec

__all__ = ["BC_SEED", "DEFAULT_ENV_KWARGS", "TEACHERS", "collect", "fit", "mse", "train_bc", "main"]

BC_SEED = 1_000_000
#: the benchmark (v1) with 10 % dropout in the data, so that the student sees held inputs
DEFAULT_ENV_KWARGS: dict[str, Any] = BENCHMARK.kwargs(dropout=0.1)
TEACHERS = ("planner", "planner_oracle", "analytic")


def collect(n_envs: int, steps: int, env_kwargs: dict[str, Any], seed: int, student: BCAgent | None = None,
            beta: float = 1.0, teacher: str = "planner", spec: ObsSpec | None = None,
            clock: bool = False) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Roll out ``n_envs`` envs for ``steps`` steps (autoreset); execute the teacher's action
    (``student is None``) or the student's, replaced by the teacher's with probability
    ``beta`` per env and step.  Returns the student's inputs ``(n, dim)`` (``spec``, default
    the student's or the env's with the motion inputs), teacher actions in ``[-1, 1]^2``
    ``(n, 2)`` and rollout statistics (success rate of the finished episodes)."""
    from vservo_gym.tools.evaluation import make_policy

    envs = gym.make_vec(vservo_gym.ENV_ID, num_envs=n_envs, vectorization_mode="vector_entry_point", **env_kwargs)
    if student is not None:
        spec, clock = student.spec, student.clock
    elif spec is None:
        spec = ObsSpec.from_env_kwargs(env_kwargs, log_diff=0.01, motion=True)
    dagger = _DAgger(make_policy(teacher, envs.unwrapped), student, beta, AgentInputs(spec, n_envs, clock),
                     np.random.default_rng([seed, 0xBC]))
    run(dagger, envs.unwrapped, [seed + i for i in range(n_envs)], [dagger], steps=steps)
    envs.close()
    stats = {"episodes_finished": dagger.n_done, "success_rate": dagger.n_succ / max(dagger.n_done, 1)}
    return np.concatenate(dagger.X), np.clip(np.concatenate(dagger.Y), -1, 1), stats


class _DAgger(Recorder):
    """The acting policy of :func:`collect` (the teacher, or the student with the teacher's
    action mixed in with probability ``beta``) and the recorder of its labelled data."""

    def __init__(self, teacher, student, beta, inputs: AgentInputs, rng) -> None:
        self.teacher, self.student, self.beta, self.inputs, self.rng = teacher, student, beta, inputs, rng
        self.X, self.Y = [], []
        self.n_done = self.n_succ = 0
        self.terminal = np.zeros(inputs.num_envs, dtype=bool)  # the obs is an episode's last (its action is ignored)

    def reset(self) -> None:
        self.teacher.reset()

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        flat = self.inputs(obs, episode_start)
        a_t = np.asarray(self.teacher.predict(obs, episode_start=episode_start)[0], np.float32)
        keep = ~self.terminal
        self.X.append(flat[keep])
        self.Y.append(self.inputs.spec.to_action(a_t[keep]))  # through the student's dead band, inverted
        act = a_t
        if self.student is not None:
            a_s = self.inputs.spec.to_command(self.student.act_flat(flat))
            act = np.where((self.rng.random(len(a_t)) < self.beta)[:, None], a_t, a_s).astype(np.float32)
        self.inputs.act(act)
        # its odometry: what the robot did (the float32 action through the limits), not what it asked
        self.teacher.executed(self.inputs.command.command)
        return act, None

    def on_step(self, envs, obs, action, reward, terminated, truncated, info, live) -> None:
        done = terminated | truncated
        self.n_done += int(done.sum())
        self.n_succ += int((info["is_success"] & done).sum())
        self.terminal = done.copy()


def fit(X: np.ndarray, Y: np.ndarray, epochs: int = 40, hidden: Sequence[int] = (128, 128), lr: float = 1e-3,
        batch_size: int = 512, seed: int = 0, net: Any = None, mean: np.ndarray | None = None,
        std: np.ndarray | None = None) -> tuple[Any, np.ndarray, np.ndarray, list[float]]:
    """Fit (or keep fitting ``net``) by MSE on ``(X, Y)``; returns ``(net, mean, std, losses)``."""
    import torch

    torch.manual_seed(seed)
    if mean is None:
        mean = X.mean(0).astype(np.float32)
        std = (X.std(0) + 1e-3).astype(np.float32)
    if net is None:
        net = make_net(X.shape[1], hidden)
    net.train()
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    xt = torch.as_tensor((X - mean) / std, dtype=torch.float32)
    yt = torch.as_tensor(Y, dtype=torch.float32)
    g = torch.Generator().manual_seed(seed)
    losses = []
    for _ in range(int(epochs)):
        perm = torch.randperm(len(xt), generator=g)
        tot = 0.0
        for i in range(0, len(xt), batch_size):
            b = perm[i : i + batch_size]
            loss = torch.mean((net(xt[b]) - yt[b]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += float(loss.detach()) * len(b)
        losses.append(tot / len(xt))
    net.eval()
    return net, mean, std, losses


def mse(agent: BCAgent, X: np.ndarray, Y: np.ndarray) -> float:
    """Mean squared error of ``agent``'s normalized actions against the teacher's."""
    return float(np.mean((agent.act_flat(X) - Y) ** 2))


def train_bc(env_kwargs: dict[str, Any] | None = None, n_envs: int = 64, steps: int = 1000, dagger: int = 2,
             epochs: int = 40, hidden: Sequence[int] = (128, 128), seed: int = BC_SEED, verbose: bool = True,
             clock: bool = False, teacher: str = "planner", motion: bool = True, log_diff: float = 0.01,
             name: str = "bc", state: bool = False, deadband: float = 0.0, betas: Sequence[float] | None = None,
             select_episodes: int = 0, compand_c: float = 0.0) -> BCAgent:
    """BC on teacher rollouts, then ``dagger`` DAgger rounds; returns the agent.

    ``state``: the student also sees the planner's filtered pose estimate
    (:class:`vservo_gym.rl.state.StateTracker`); ``deadband``: its actions pass a dead band
    (:attr:`ObsSpec.deadband`); ``betas``: the teacher's share of the steps in each DAgger round
    (default ``0.5 ** r``); ``select_episodes > 0``: after each round the student is validated on
    that many episodes of the validation seeds (:data:`baselines.common.EVAL_SEED`, the env's own
    episodes without dropout) and the best round's student is returned (the trainers' checkpoint
    selection; the test seeds are not used); ``compand_c > 0``: the network fits the actions
    through the mu-law :func:`vservo_gym.rl.bc.compand` (a relative precision for small actions)."""
    import torch

    torch.set_num_threads(1)
    if teacher not in TEACHERS:
        raise ValueError(f"teacher must be one of {TEACHERS}, got {teacher!r}")
    betas = _betas(betas, dagger)
    compand_c = checks.real(compand_c, "compand_c", 0.0, 1.0)  # before any data
    kw = dict(DEFAULT_ENV_KWARGS if env_kwargs is None else env_kwargs)
    spec = dataclasses.replace(ObsSpec.from_env_kwargs(kw, log_diff=log_diff, motion=motion), state=bool(state),
                               deadband=float(deadband))
    t0 = time.perf_counter()
    X, Y, st = collect(n_envs, steps, kw, seed, teacher=teacher, spec=spec, clock=clock)
    if verbose:
        print(f"teacher rollouts: {len(X)} samples, success {st['success_rate']:.2f} of {st['episodes_finished']} episodes "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    Y = compand(Y, compand_c)  # the network's targets, once per sample
    net, mean, std, losses = fit(X, Y, epochs, hidden, seed=seed)
    history = [{"round": 0, "samples": len(X), "loss": losses[-1], "wall_s": time.perf_counter() - t0, **st}]
    agent = BCAgent(net, spec, mean, std, clock=clock, compand=compand_c)
    best = _select(agent, kw, select_episodes, history[-1], verbose)
    for r in range(1, dagger + 1):
        beta = betas[r - 1]
        Xr, Yr, st = collect(n_envs, steps, kw, seed + r * 100_000, student=agent, beta=beta, teacher=teacher)
        X, Y = np.concatenate([X, Xr]), np.concatenate([Y, compand(Yr, compand_c)])
        net, _, _, losses = fit(X, Y, max(epochs // 2, 1), hidden, seed=seed + r, net=net, mean=mean, std=std)
        agent = BCAgent(net, spec, mean, std, clock=clock, compand=compand_c)
        history.append({"round": r, "beta": beta, "samples": len(X), "loss": losses[-1], "wall_s": time.perf_counter() - t0, **st})
        if verbose:
            print(f"DAgger round {r} (beta {beta:.2f}): student-driven success {st['success_rate']:.2f}; "
                  f"{len(X)} samples, loss {losses[-1]:.4f} ({time.perf_counter() - t0:.0f} s)", flush=True)
        best = max(best, _select(agent, kw, select_episodes, history[-1], verbose), key=lambda b: b[0])
    if select_episodes:
        agent = best[1]
        if verbose:
            print(f"kept the student of round {best[2]} (validation parked {best[0]:.2f})", flush=True)
    agent.meta = {"name": name, "algo": "bc+dagger" if dagger else "bc", "clock": clock, "teacher": teacher,
                  "env_id": vservo_gym.ENV_ID, "env_kwargs": kw, "hidden": list(hidden), "n_envs": n_envs,
                  "steps": steps, "dagger": dagger, "epochs": epochs, "seed": seed, "history": history,
                  "betas": betas, "select_episodes": int(select_episodes), "compand": float(compand_c), "state": bool(state),
                  "num_timesteps": int(n_envs * steps * (dagger + 1)), "train_time_s": time.perf_counter() - t0}
    agent.name = name
    agent.env_kwargs = dict(kw)
    return agent


def _betas(betas: Sequence[float] | None, dagger: int) -> list[float]:
    """The teacher's share per DAgger round (default ``0.5 ** r``), checked: one number in [0, 1] per round."""
    if betas is None:
        return [0.5 ** r for r in range(1, dagger + 1)]
    try:
        out = [float(b) for b in betas]
    except (TypeError, ValueError):
        out = []
    if len(out) != dagger or not all(0.0 <= b <= 1.0 for b in out):
        raise ValueError(f"betas must be {dagger} numbers in [0, 1] (one per DAgger round), got {betas!r}")
    return out


def _select(agent: BCAgent, env_kwargs: dict[str, Any], episodes: int, record: dict[str, Any],
            verbose: bool) -> tuple[float, BCAgent, int]:
    """``(validation parked rate, a copy of agent, round)``; the rate is also put in ``record``."""
    if not episodes:
        return (0.0, agent, record["round"])
    import copy

    from baselines.common import EVAL_SEED
    from baselines.validation import ValidationEnvs, validate

    kw = {k: v for k, v in env_kwargs.items() if k != "dropout"}
    kept = copy.deepcopy(agent)  # the next round trains agent's network in place
    _, _, successes = validate(kept, ValidationEnvs(vservo_gym.ENV_ID, agent.spec, kw, 50), episodes, EVAL_SEED)
    kept.reset()  # its inputs of the validation episodes
    record["validation_parked"] = rate = float(np.mean(successes))
    if verbose:
        print(f"  round {record['round']}: validation parked {rate:.2f} ({episodes} episodes)", flush=True)
    return (rate, kept, record["round"])


def main(argv: list[str] | None = None) -> BCAgent:
    p = argparse.ArgumentParser(prog="python -m baselines.imitation",
                                description="Behaviour cloning / DAgger of a reference policy into an MLP agent")
    p.add_argument("--out", default="vservo_gym/rl/agents/dagger_planner.pt", help="the agent file (default: %(default)s)")
    p.add_argument("--teacher", default="planner", choices=TEACHERS, help="the reference policy imitated (default: planner)")
    p.add_argument("--envs", type=positive_int, default=64, help="envs collecting data at once (default: 64)")
    p.add_argument("--steps", type=positive_int, default=1000, help="steps per data round (per env)")
    p.add_argument("--dagger", type=nonneg_int, default=2, help="DAgger rounds after BC (0 = plain BC)")
    p.add_argument("--epochs", type=positive_int, default=40, help="training epochs per round (default: 40)")
    p.add_argument("--hidden", default="128,128", help="hidden layer sizes, comma separated (default: 128,128)")
    p.add_argument("--noise-px", type=float_in(0.0, None), default=DEFAULT_ENV_KWARGS["noise_px"],
                   help="pixel noise of the data (default: the benchmark's)")
    p.add_argument("--dropout", type=spec_float(ParkingConfig, "dropout"), default=DEFAULT_ENV_KWARGS["dropout"],
                   help="feature dropout of the data (default: 0.1)")
    p.add_argument("--seed", type=nonneg_int, default=BC_SEED, help="seed of the data envs and the network (default: %(default)s)")
    p.add_argument("--clock", action="store_true", help="also feed the episode clock t/100 s (not in the env observation)")
    p.add_argument("--no-motion", action="store_true", help="without the 4 motion-estimate inputs")
    p.add_argument("--state", action="store_true", help="also feed the planner's filtered pose estimate (8 inputs)")
    p.add_argument("--deadband", type=float_in(0.0, 0.5), default=0.0, help="the student's action dead band (default: 0)")
    p.add_argument("--compand", type=float_in(0.0, 1.0), default=0.0,
                   help="fit the actions through the mu-law with this constant, e.g. 0.02 (default: 0, the actions)")
    p.add_argument("--betas", default=None, help="the teacher's share of the steps per DAgger round, comma separated "
                                                  "(default: 0.5, 0.25, ... halving)")
    p.add_argument("--select", type=nonneg_int, default=0, help="validate each round's student on this many episodes "
                                                                 "of the validation seeds and keep the best (default: 0, the last)")
    a = p.parse_args(argv)
    try:  # before any data is collected
        hidden = tuple(int(h) for h in a.hidden.split(","))
        if min(hidden) < 1:
            raise ValueError
    except ValueError:
        p.error(f"--hidden {a.hidden!r}: expected positive integers separated by commas, e.g. 128,128")
    betas = None
    if a.betas is not None:
        try:
            betas = _betas(a.betas.split(","), a.dagger)
        except ValueError:
            p.error(f"--betas {a.betas!r}: expected {a.dagger} numbers in [0, 1] separated by commas (one per --dagger round)")
    try:
        check_writable(a.out, "--out")
    except ValueError as exc:
        p.error(str(exc))
    kw = {**DEFAULT_ENV_KWARGS, "noise_px": a.noise_px, "dropout": a.dropout}
    from pathlib import Path

    agent = train_bc(kw, a.envs, a.steps, a.dagger, a.epochs, hidden, a.seed,
                     clock=a.clock, teacher=a.teacher, motion=not a.no_motion, name=Path(a.out).stem, state=a.state,
                     deadband=a.deadband, betas=betas, select_episodes=a.select, compand_c=a.compand)
    path = agent.save(a.out)
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} kB) in {agent.meta['train_time_s']:.0f} s")
    return agent


if __name__ == "__main__":
    main()
