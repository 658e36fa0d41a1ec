"""Behaviour cloning (and DAgger) of the analytic policy into a small MLP agent.

The student sees exactly what the RL agents see (:class:`vservo_gym.rl.obs.ObsSpec`: the
current and desired image, visibility, their masked difference and the robot's own last
command; no clock, no estimator state) and outputs ``(v/v_max, w/w_max)`` through a tanh.
The teacher is :class:`vservo_gym.policies.AnalyticPolicy` (estimator + time-varying
controller of the paper), run on the native vector env of ``vservo/Parking-v1``.

* **BC**: roll the teacher out (``--envs`` envs x ``--steps`` steps, autoreset), record
  ``(flattened obs, teacher action)``, fit by MSE.
* **DAgger** (``--dagger R`` rounds): roll the *student* out (with probability ``beta``
  per step the teacher's action is executed instead, ``beta`` halving each round), label
  every visited observation with the teacher's action, aggregate and refit.  The teacher
  is stateful (filters, clock, latched stop): it is stepped on the same observation stream
  as the student, so its labels are what it would do having seen that history.

Training seeds: the data envs are reset with seeds from :data:`BC_SEED` (1,000,000 + ...),
disjoint from the comparison's 20,000,000 + k and the RL evaluation's 10,000,000 + k.

``python -m baselines.imitation --out vservo_gym/rl/agents/bc.pt`` (defaults: 64 envs x 1000
steps, 2 DAgger rounds, 40 epochs; about 2 minutes on one core) writes a ``.pt`` of ~85 kB
that :func:`load_bc` (and ``vservo-gym compare``, which picks up
``vservo_gym/rl/agents/bc*.pt``) loads as an agent with SB3's ``predict`` on raw observations.

``--clock`` (``bc_clock.pt``) also feeds the student the episode clock ``t / 100 s``: the
teacher's law (49)/(52) is time-varying (``e^{alpha t}``, a clock reset at each episode),
which a memoryless policy on the image cannot reproduce; the variant measures how much
of BC's gap that explains.  The clock is the agent's own counter (reset by
``episode_start``), not part of the env observation.
"""
from __future__ import annotations

import argparse
import time
from typing import Any, Sequence

import numpy as np

import gymnasium as gym
import vservo_gym  # noqa: F401
from vservo_gym.tools.rollout import Recorder, run

from vservo_gym.rl.bc import BCAgent, load_bc, make_net, with_clock
from vservo_gym.rl.obs import CommandTracker, ObsSpec

__all__ = ["BC_SEED", "DEFAULT_ENV_KWARGS", "BCAgent", "make_net", "collect", "fit", "train_bc", "load_bc", "main"]

BC_SEED = 1_000_000
DEFAULT_ENV_KWARGS: dict[str, Any] = {"scene": "random", "n_features": 4, "noise_px": 0.3, "dropout": 0.1}


def collect(n_envs: int, steps: int, env_kwargs: dict[str, Any], seed: int, student: BCAgent | None = None,
            beta: float = 1.0, teacher_kwargs: dict[str, Any] | None = None, clock: bool = False) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Roll out ``n_envs`` envs for ``steps`` steps (autoreset); execute the teacher's action
    (``student is None``) or the student's, replaced by the teacher's with probability
    ``beta`` per env and step.  Returns flattened observations ``(n, dim)``, teacher actions
    in ``[-1, 1]^2`` ``(n, 2)`` and rollout statistics (success rate of finished episodes)."""
    from vservo_gym.policies import AnalyticPolicy

    envs = gym.make_vec("vservo/Parking-v1", num_envs=n_envs, vectorization_mode="vector_entry_point", **env_kwargs)
    spec = ObsSpec.from_env_kwargs(env_kwargs)
    teacher = AnalyticPolicy(dt=spec.dt, action_space=envs.single_action_space, **(teacher_kwargs or {}))
    dagger = _DAgger(teacher, student, beta, spec, n_envs, clock, np.random.default_rng([seed, 0xBC]))
    run(dagger, envs.unwrapped, [seed + i for i in range(n_envs)], [dagger], steps=steps)
    envs.close()
    stats = {"episodes_finished": dagger.n_done, "success_rate": dagger.n_succ / max(dagger.n_done, 1)}
    return np.concatenate(dagger.X), np.clip(np.concatenate(dagger.Y), -1, 1), stats


class _DAgger(Recorder):
    """The acting policy of :func:`collect` (the teacher, or the student with the teacher's
    action mixed in with probability ``beta``) and the recorder of its labelled data; the
    rollout runner passes the teacher the right ``episode_start`` flags."""

    def __init__(self, teacher, student, beta, spec, n_envs, clock, rng) -> None:
        self.teacher, self.student, self.beta, self.spec, self.clock, self.rng = teacher, student, beta, spec, clock, rng
        self.tracker = CommandTracker(spec, n_envs)
        self.t = np.zeros(n_envs)
        self.X, self.Y = [], []
        self.n_done = self.n_succ = 0

    def reset(self) -> None:
        self.teacher.reset()

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        spec = self.spec
        flat = spec.flatten(obs, self.tracker.command)
        if self.clock:
            flat = with_clock(flat, self.t)
        a_t = np.asarray(self.teacher.predict(obs, episode_start=episode_start)[0], np.float32)
        self.X.append(flat)
        self.Y.append(a_t / spec.scale)
        act = a_t
        if self.student is not None:
            a_s = self.student.act_flat(flat) * spec.scale
            act = np.where((self.rng.random(len(a_t)) < self.beta)[:, None], a_t, a_s).astype(np.float32)
        self.tracker.update(act)
        return act, None

    def on_step(self, envs, obs, action, reward, terminated, truncated, info, live) -> None:
        done = terminated | truncated
        self.n_done += int(done.sum())
        self.n_succ += int((info["is_success"] & done).sum())
        self.tracker.reset(done)
        self.t = np.where(done, 0.0, self.t + self.spec.dt)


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
             clock: bool = False) -> BCAgent:
    """BC on teacher rollouts, then ``dagger`` DAgger rounds; returns the agent."""
    import torch

    torch.set_num_threads(1)
    kw = dict(DEFAULT_ENV_KWARGS if env_kwargs is None else env_kwargs)
    spec = ObsSpec.from_env_kwargs(kw)
    t0 = time.perf_counter()
    X, Y, st = collect(n_envs, steps, kw, seed, clock=clock)
    if verbose:
        print(f"teacher rollouts: {len(X)} samples, success {st['success_rate']:.2f} of {st['episodes_finished']} episodes "
              f"({time.perf_counter() - t0:.0f} s)")
    net, mean, std, losses = fit(X, Y, epochs, hidden, seed=seed)
    history = [{"round": 0, "samples": len(X), "loss": losses[-1], **st}]
    agent = BCAgent(net, spec, mean, std, clock=clock)
    for r in range(1, dagger + 1):
        beta = 0.5 ** r
        Xr, Yr, st = collect(n_envs, steps, kw, seed + r * 100_000, student=agent, beta=beta, clock=clock)
        X, Y = np.concatenate([X, Xr]), np.concatenate([Y, Yr])
        net, _, _, losses = fit(X, Y, max(epochs // 2, 1), hidden, seed=seed + r, net=net, mean=mean, std=std)
        agent = BCAgent(net, spec, mean, std, clock=clock)
        history.append({"round": r, "beta": beta, "samples": len(X), "loss": losses[-1], **st})
        if verbose:
            print(f"DAgger round {r} (beta {beta:.2f}): student-driven success {st['success_rate']:.2f}; "
                  f"{len(X)} samples, loss {losses[-1]:.4f} ({time.perf_counter() - t0:.0f} s)")
    agent.meta = {"name": "bc", "algo": "bc+dagger" if dagger else "bc", "clock": clock, "teacher": "AnalyticPolicy()",
                  "env_id": "vservo/Parking-v1", "env_kwargs": kw, "hidden": list(hidden), "n_envs": n_envs,
                  "steps": steps, "dagger": dagger, "epochs": epochs, "seed": seed, "history": history,
                  "train_time_s": time.perf_counter() - t0}
    return agent


def main(argv: list[str] | None = None) -> BCAgent:
    p = argparse.ArgumentParser(prog="python -m baselines.imitation",
                                description="Behaviour cloning / DAgger of the analytic policy into an MLP agent")
    p.add_argument("--out", default="vservo_gym/rl/agents/bc.pt", help="the agent file (default: vservo_gym/rl/agents/bc.pt)")
    p.add_argument("--envs", type=int, default=64, help="envs collecting data at once (default: 64)")
    p.add_argument("--steps", type=int, default=1000, help="steps per data round (per env)")
    p.add_argument("--dagger", type=int, default=2, help="DAgger rounds after BC (0 = plain BC)")
    p.add_argument("--epochs", type=int, default=40, help="training epochs per round (default: 40)")
    p.add_argument("--hidden", default="128,128", help="hidden layer sizes, comma separated (default: 128,128)")
    p.add_argument("--noise-px", type=float, default=DEFAULT_ENV_KWARGS["noise_px"], help="pixel noise of the data (default: the benchmark's)")
    p.add_argument("--dropout", type=float, default=DEFAULT_ENV_KWARGS["dropout"], help="feature dropout of the data (default: the benchmark's)")
    p.add_argument("--seed", type=int, default=BC_SEED, help="seed of the data envs and the network (default: %(default)s)")
    p.add_argument("--clock", action="store_true", help="also feed the episode clock t/100 s (not in the env observation)")
    a = p.parse_args(argv)
    kw = {**DEFAULT_ENV_KWARGS, "noise_px": a.noise_px, "dropout": a.dropout}
    agent = train_bc(kw, a.envs, a.steps, a.dagger, a.epochs, tuple(int(h) for h in a.hidden.split(",")), a.seed,
                     clock=a.clock)
    path = agent.save(a.out)
    print(f"wrote {path} ({path.stat().st_size / 1024:.0f} kB) in {agent.meta['train_time_s']:.0f} s")
    return agent


if __name__ == "__main__":
    main()
