"""Environment throughput against Gymnasium's CartPole, measured in one process.

    python benchmarks/env_speed.py [--seconds 1] [--rounds 3] [--quick] [--pixels | --contended]

Prints steps/s of ``vservo/Parking-v1`` (single env via ``gym.make``, 4 features) and of
the native vector env at 256 and 4096 envs, beside ``CartPole-v1`` (single, via
``gym.make``) and CartPole's native vector env at 256, with the ratios the targets are
stated in.  Actions are random and pre-drawn; episodes reset as they end.

``--contended`` prints that table (quiet) and then measures the vector env at 256 and 4096 envs with one competing CPU-bound
process per core running (started and stopped by the benchmark): the measured build choice
(the default, :mod:`vservo_gym.sim.threads`) and the parallel build always, each paired with
one thread under the same load, and the measured choice paired with CartPole's vector env
at the same batch size under the same load.

``--pixels`` measures the image observation instead (``observation="image"``, 84x84, the
default sensor; :mod:`vservo_gym.envs.observation`): the single env and the vector env at
256 envs (frames/s = env steps/s, one frame per env and step), each paired with CartPole
(single, vector 256) measured back to back, and the front-end env (``"frontend"``, full
resolution) single.
"""
from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import vservo_gym  # noqa: F401

PARKING = dict(scene="random", n_features=4)


def single_rate(env_id: str, seconds: float, **kwargs) -> float:
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(1000)]
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for a in actions:
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                env.reset()
        n += len(actions)
    return n / (time.perf_counter() - t0)


def vector_rate(env_id: str, num_envs: int, seconds: float, **kwargs) -> float:
    envs = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
    envs.reset(seed=0)
    envs.action_space.seed(0)
    actions = [envs.action_space.sample() for _ in range(16)]
    for a in actions * 2:  # warm up: compiled code loaded, thread pool started
        envs.step(a)
    chooser = getattr(getattr(envs.unwrapped, "sim", None), "threads", None)
    while chooser is not None and chooser.fixed is None and chooser.measurements == 0:  # and the build chosen once
        envs.step(actions[0])
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for a in actions:
            envs.step(a)
        n += len(actions) * num_envs
    return n / (time.perf_counter() - t0)


def _paired(ref, ours, rounds: int) -> tuple[float, float, float]:
    """Median rates and median ratio of ``ours`` against ``ref`` over ``rounds`` pairs run
    back to back: the machines here change speed within seconds, so each ratio compares
    two runs made side by side."""
    pairs = [(ref(), ours()) for _ in range(rounds)]
    r, o = np.array(pairs).T
    return float(np.median(r)), float(np.median(o)), float(np.median(o / r))


IMAGE = dict(PARKING, observation="image")


def pixel_rows(sec: float, rounds: int) -> list[tuple[str, float, str, str]]:
    cart, img, r1 = _paired(lambda: single_rate("CartPole-v1", sec), lambda: single_rate("vservo/Parking-v1", sec, **IMAGE), rounds)
    cart_vec, vec, r2 = _paired(lambda: vector_rate("CartPole-v1", 256, sec),
                                lambda: vector_rate("vservo/Parking-v1", 256, sec, **IMAGE), rounds)
    front = float(np.median([single_rate("vservo/Parking-v1", sec, **dict(PARKING, observation="frontend")) for _ in range(rounds)]))
    return [
        ("CartPole-v1, single", cart, "", ""),
        ("Parking-v1 image 84x84, single", img, f"{r1:.3f}x CartPole", ">= 5,000/s"),
        ("CartPole-v1, vector 256", cart_vec, "", ""),
        ("Parking-v1 image 84x84, vector 256", vec, f"{r2:.3f}x CartPole vector", ">= 50,000 frames/s"),
        ("Parking-v1 frontend 680x420, single", front, f"{front / cart:.4f}x CartPole", ""),
    ]


def _busy(seconds: float) -> None:
    """A CPU-bound loop that stops itself after ``seconds`` (the competing load)."""
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def contended_rows(sec: float, rounds: int) -> list[tuple[str, float, str, str]]:
    """The vector env with as many competing CPU-bound processes as cores, measured by build
    choice: measured (default), one thread, and the parallel build always (0.7.0's default)."""
    import multiprocessing as mp
    import os

    cores = os.cpu_count() or 1
    n_meas = 12 * rounds + 4  # measurements below, each about ``sec`` long, plus start-up
    procs = [mp.get_context("spawn").Process(target=_busy, args=(n_meas * sec + 30.0,), daemon=True) for _ in range(cores)]
    for p in procs:
        p.start()
    try:
        time.sleep(1.0)
        rows = []
        for n in (256, 4096):
            one, auto, r_one = _paired(lambda: vector_rate("vservo/Parking-v1", n, sec, num_threads=1, **PARKING),
                                       lambda: vector_rate("vservo/Parking-v1", n, sec, **PARKING), rounds)
            _, always, r_always = _paired(lambda: vector_rate("vservo/Parking-v1", n, sec, num_threads=1, **PARKING),
                                          lambda: vector_rate("vservo/Parking-v1", n, sec, num_threads=cores, **PARKING),
                                          rounds)
            cart, _, r_cart = _paired(lambda: vector_rate("CartPole-v1", n, sec),
                                      lambda: vector_rate("vservo/Parking-v1", n, sec, **PARKING), rounds)
            rows += [(f"Parking-v1, vector {n}, 1 thread", one, "", ""),
                     (f"Parking-v1, vector {n}, measured", auto, f"{r_one:.2f}x 1 thread, {r_cart:.2f}x CartPole",
                      ">= 0.9x, >= 1.0x"),
                     (f"Parking-v1, vector {n}, parallel", always, f"{r_always:.2f}x 1 thread", ""),
                     (f"CartPole-v1, vector {n}", cart, "", "")]
        return rows
    finally:
        for p in procs:
            p.terminate()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=0.5, help="time per measurement")
    ap.add_argument("--rounds", type=int, default=5, help="pairs of measurements (medians are reported)")
    ap.add_argument("--quick", action="store_true", help="0.3 s per measurement, one round")
    ap.add_argument("--pixels", action="store_true", help="the image and front-end observations instead")
    ap.add_argument("--contended", action="store_true",
                    help="the vector env beside one competing CPU-bound process per core, by build choice")
    args = ap.parse_args(argv)
    sec, rounds = (0.3, 1) if args.quick else (args.seconds, args.rounds)
    if args.pixels:
        return _print(pixel_rows(sec, rounds))
    if args.contended:
        print("quiet:")
    _print(quiet_rows(sec, rounds))
    if args.contended:
        print(f"\nunder load: {__import__('os').cpu_count()} competing CPU-bound processes")
        _print(contended_rows(sec, rounds))
    return 0


def quiet_rows(sec: float, rounds: int) -> list[tuple[str, float, str, str]]:
    """The single env and the vector env at 256 and 4096 envs beside CartPole, nothing else running."""
    cart, ours, r1 = _paired(lambda: single_rate("CartPole-v1", sec), lambda: single_rate("vservo/Parking-v1", sec, **PARKING), rounds)
    cart_vec, vec256, r2 = _paired(lambda: vector_rate("CartPole-v1", 256, sec),
                                   lambda: vector_rate("vservo/Parking-v1", 256, sec, **PARKING), rounds)
    vec4096 = float(np.median([vector_rate("vservo/Parking-v1", 4096, sec, **PARKING) for _ in range(rounds)]))
    return [
        ("CartPole-v1, single", cart, "", ""),
        ("Parking-v1, single (4 features)", ours, f"{r1:.2f}x CartPole", ">= 1.2x"),
        ("CartPole-v1, vector 256", cart_vec, "", ""),
        ("Parking-v1, vector 256", vec256, f"{r2:.2f}x CartPole vector", ">= 1.5x"),
        ("Parking-v1, vector 4096", vec4096, f"{vec4096 / 1e7:.2f}x 10M", ">= 10M steps/s"),
    ]


def _print(rows: list[tuple[str, float, str, str]]) -> int:
    print(f"| {'env':<36} | {'env-steps/s':>12} | {'ratio':<26} | {'target':<18} |")
    print(f"|{'-' * 38}|{'-' * 14}|{'-' * 28}|{'-' * 20}|")
    for name, rate, ratio, target in rows:
        print(f"| {name:<36} | {rate:>12,.0f} | {ratio:<26} | {target:<18} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
