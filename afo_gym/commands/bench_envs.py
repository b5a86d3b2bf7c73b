"""Env throughput, measured in one process next to Pendulum-v1 (the speed anchor).

    afo-gym bench-envs [--seconds 0.3] [--rounds 15] [--out DIR]

Prints steps/s of AFO-HalfCar-v0 and AFO-MassSpringDamper-v0 through ``gym.make`` (with
random actions, resets included), Pendulum-v1 through ``gym.make``, their ratio, and the
native vector env's env-steps/s at N = 1, 16, 256 with its ratio to the single env.
Every figure is measured in ``--rounds`` interleaved rounds and reported as the median; each
ratio is the median of the per-round ratios (figure and reference measured back to back).
Targets: AFO-HalfCar-v0 ≥ 0.25× Pendulum-v1; vector N = 256 ≥ 5× the single env.  Writes
every sample to ``bench_envs.json`` in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numba
import numpy as np
from tqdm import tqdm

import afo_gym  # noqa: F401
from afo_gym.commands import command_parser

#: Figure → target ratio: AFO-HalfCar-v0 vs Pendulum-v1, vector N = 256 vs the single env.
TARGETS = {"half_car_vs_pendulum": 0.25, "vec256_vs_single": 5.0}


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


def verdict(res: dict, key: str) -> str:
    """"met" or "MISSED": whether the ratio ``res[key]`` reaches its target."""
    return "met" if res[key] >= TARGETS[key] else "MISSED"


def parser() -> argparse.ArgumentParser:
    p = command_parser(__name__, __doc__)
    p.add_argument("--seconds", type=float, default=0.3,
                   help="measuring time per figure and round")
    p.add_argument("--rounds", type=int, default=15,
                   help="interleaved rounds; each figure is the median over them")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> dict:
    p = parser()
    args = p.parse_args(argv)
    if args.seconds <= 0 or args.rounds < 1:
        p.error("--seconds must be > 0 and --rounds >= 1")
    # Each figure is measured right after the one it is compared with (the same slow or
    # fast spell of a shared machine hits both), and every ratio is the median of the
    # per-round ratios.
    meters = {"pendulum": SingleRate("Pendulum-v1"), "half_car": SingleRate("AFO-HalfCar-v0")}
    for n in (256, 16, 1):
        meters[f"half_car_vec_{n}"] = VectorRate("AFO-HalfCar-v0", n)
    meters["mass_spring_damper"] = SingleRate("AFO-MassSpringDamper-v0")
    samples: dict[str, list[float]] = {k: [] for k in meters}
    for _ in tqdm(range(args.rounds), desc="bench-envs", unit="round",
                  disable=args.no_progress):
        for key, meter in meters.items():
            samples[key].append(meter(args.seconds))
    res: dict = {"numba_threads": numba.get_num_threads(), "rounds": args.rounds,
                 "seconds": args.seconds, "samples": samples}
    res.update({k: float(np.median(v)) for k, v in samples.items()})

    def ratio(key: str, ref: str) -> tuple[float, float, float]:
        r = np.array(samples[key]) / np.array(samples[ref])
        return tuple(float(q) for q in np.percentile(r, [50, 25, 75]))

    print(f"{'figure (median of ' + str(args.rounds) + ' rounds)':<34}{'steps/s':>12}"
          f"{'ratio':>8}  (quartiles of the per-round ratio)")
    print(f"{'Pendulum-v1 (gym.make)':<34}{res['pendulum']:>12,.0f}{1.0:>8.2f}")
    rows = [("half_car", "AFO-HalfCar-v0 (gym.make)", "pendulum", "× Pendulum"),
            ("mass_spring_damper", "AFO-MassSpringDamper-v0 (gym.make)", "pendulum",
             "× Pendulum")]
    rows += [(f"half_car_vec_{n}", f"AFO-HalfCar-v0 vector N={n}", "half_car", "× single env")
             for n in (1, 16, 256)]
    for key, label, ref, unit in rows:
        mid, lo, hi = ratio(key, ref)
        res[f"{key}_ratio"] = mid
        print(f"{label:<34}{res[key]:>12,.0f}{mid:>8.2f}  {unit} ({lo:.2f}–{hi:.2f})")
    res["half_car_vs_pendulum"] = res["half_car_ratio"]
    res["vec256_vs_single"] = res["half_car_vec_256_ratio"]
    print(f"targets: half-car ≥ {TARGETS['half_car_vs_pendulum']:g}× Pendulum: "
          f"{res['half_car_vs_pendulum']:.2f} ({verdict(res, 'half_car_vs_pendulum')}); "
          f"vector N=256 ≥ {TARGETS['vec256_vs_single']:g}× single: "
          f"{res['vec256_vs_single']:.2f} ({verdict(res, 'vec256_vs_single')})")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_envs.json").write_text(json.dumps(res, indent=2) + "\n")
    print(f"-> {args.out / 'bench_envs.json'}")
    return res
