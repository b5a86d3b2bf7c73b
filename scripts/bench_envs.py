"""Env throughput, measured in one process next to Pendulum-v1 (the speed anchor).

    python scripts/bench_envs.py [--seconds 1] [--rounds 5] [--json PATH]

Prints steps/s of AFO-HalfCar-v0 and AFO-MassSpringDamper-v0 through ``gym.make`` (with
random actions, resets included), Pendulum-v1 through ``gym.make``, their ratio, and the
native vector env's env-steps/s at N = 1, 16, 256 with its ratio to the single env.
Every figure is measured in ``--rounds`` interleaved rounds and reported as the median.
Targets: AFO-HalfCar-v0 ≥ 0.25× Pendulum-v1; vector N = 256 ≥ 5× the single env.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numba
import numpy as np

import afo_gym  # noqa: F401


class SingleRate:
    """Steps/s of one env through ``gym.make`` with random actions (resets included)."""

    def __init__(self, env_id: str, **kwargs) -> None:
        self.env = gym.make(env_id, **kwargs)
        self.env.reset(seed=0)
        actions = np.random.default_rng(0).uniform(-1, 1, (256,) + self.env.action_space.shape)
        self.actions = actions.astype(np.float32)
        self(0.0)  # warm-up (JIT, caches)

    def __call__(self, seconds: float) -> float:
        steps, start = 0, time.perf_counter()
        while True:
            for a in self.actions:
                _, _, terminated, truncated, _ = self.env.step(a)
                if terminated or truncated:
                    self.env.reset()
            steps += len(self.actions)
            if time.perf_counter() - start >= seconds:
                return steps / (time.perf_counter() - start)


class VectorRate:
    """Env-steps/s of the native vector env of ``n`` elements with random actions."""

    def __init__(self, env_id: str, n: int) -> None:
        self.n = n
        self.venv = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
        self.venv.reset(seed=0)
        self.actions = np.random.default_rng(0).uniform(-1, 1, (8,) + self.venv.action_space.shape)
        self(0.0)

    def __call__(self, seconds: float) -> float:
        steps, start = 0, time.perf_counter()
        while True:
            for a in self.actions:
                self.venv.step(a)
            steps += len(self.actions) * self.n
            if time.perf_counter() - start >= seconds:
                return steps / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=1.0, help="measuring time per figure and round")
    p.add_argument("--rounds", type=int, default=5,
                   help="interleaved rounds; each figure is the median over them")
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    meters = {"pendulum": SingleRate("Pendulum-v1"), "half_car": SingleRate("AFO-HalfCar-v0"),
              "mass_spring_damper": SingleRate("AFO-MassSpringDamper-v0")}
    for n in (1, 16, 256):
        meters[f"half_car_vec_{n}"] = VectorRate("AFO-HalfCar-v0", n)
    # Interleaved rounds, so that a slow spell of a shared machine hits every figure alike.
    samples: dict[str, list[float]] = {k: [] for k in meters}
    for _ in range(max(1, args.rounds)):
        for key, meter in meters.items():
            samples[key].append(meter(args.seconds))
    res: dict = {"numba_threads": numba.get_num_threads(), "rounds": args.rounds,
                 "samples": samples}
    res.update({k: float(np.median(v)) for k, v in samples.items()})
    anchor = res["pendulum"]
    print(f"{'figure (median of ' + str(args.rounds) + ' rounds)':<34}{'steps/s':>12}{'ratio':>10}")
    print(f"{'Pendulum-v1 (gym.make)':<34}{anchor:>12,.0f}{1.0:>10.2f}")
    for key, label in (("half_car", "AFO-HalfCar-v0 (gym.make)"),
                       ("mass_spring_damper", "AFO-MassSpringDamper-v0 (gym.make)")):
        print(f"{label:<34}{res[key]:>12,.0f}{res[key] / anchor:>10.2f}  × Pendulum")
    for n in (1, 16, 256):
        r = res[f"half_car_vec_{n}"]
        print(f"{f'AFO-HalfCar-v0 vector N={n}':<34}{r:>12,.0f}{r / res['half_car']:>10.2f}"
              "  × single env")
    res["half_car_vs_pendulum"] = res["half_car"] / anchor
    res["vec256_vs_single"] = res["half_car_vec_256"] / res["half_car"]
    per_round = [v / s for v, s in zip(samples["half_car_vec_256"], samples["half_car"],
                                                strict=True)]
    print(f"vector N=256 / single per round: {', '.join(f'{r:.2f}' for r in per_round)}")
    print(f"targets: half-car ≥ 0.25× Pendulum: {res['half_car_vs_pendulum']:.2f} "
          f"({'met' if res['half_car_vs_pendulum'] >= 0.25 else 'MISSED'}); "
          f"vector N=256 ≥ 5× single: {res['vec256_vs_single']:.2f} "
          f"({'met' if res['vec256_vs_single'] >= 5 else 'MISSED'})")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(res, f, indent=2)
    return res


if __name__ == "__main__":
    main()
