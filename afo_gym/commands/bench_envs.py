"""Env throughput, measured in one process next to Pendulum-v1 (the speed anchor).

    afo-gym bench-envs [--seconds 0.3] [--rounds 15] [--ppo] [--out DIR]

Prints steps/s of AFO-HalfCar-v0 (the paper's T1.1 and the stiff arctan term T1.5 with
μ = 1, k_o = 1000) and AFO-MassSpringDamper-v0 through ``gym.make`` (random actions, resets
included), Pendulum-v1 through ``gym.make``, and the native vector env's env-steps/s at
N = 1, 16, 256, and at N = 256 on one thread (what the second thread adds).  Every figure
is measured in ``--rounds`` interleaved rounds and reported as the median; each ratio is
the median of the per-round ratios (figure and reference measured back to back).  ``--ppo``
adds SB3 PPO's wall-clock steps/s on AFO-HalfCar-v0 (native vector env through the SB3
adapter) against PPO on Pendulum-v1 (SB3's DummyVecEnv), same settings and wrappers,
``torch.set_flush_denormal(True)``, one torch thread.  Targets: see
:data:`TARGETS`.  Two yardsticks for the vector env's thread scaling: what the machine's
threads give on a loop bound by the FMA units alone (:class:`FMARate`), and the one-thread
vector env pinned to each of the first two CPUs in turn (:class:`PinnedRate`; Linux), since
a parallel step waits for its slower thread.  Writes every sample to ``bench_envs.json`` in
``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable

import gymnasium as gym
import numba
import numpy as np
from numba import njit, prange
from tqdm import tqdm

import afo_gym  # noqa: F401
from afo_gym.commands import command_parser, positive_float, positive_int

#: Figure → (what it compares, target ratio).
TARGETS = {
    "half_car_vs_pendulum": ("AFO-HalfCar-v0 / Pendulum-v1", 0.6),
    "vec256_vs_pendulum": ("vector N=256 env-steps / Pendulum-v1 steps", 3.0),
    "t15_vs_t11": ("AFO-HalfCar-v0 T1.5 / T1.1", 0.5),
    "msd_vs_pendulum": ("AFO-MassSpringDamper-v0 / Pendulum-v1", 0.4),
    "ppo_vs_pendulum": ("PPO on AFO-HalfCar-v0 / PPO on Pendulum-v1", 0.8),
}
#: The stiff corrective term of the #12 speed target (the env picks IMEX for it).
STIFF = dict(kappa="T1.5", mu=1.0, k_o=1000.0)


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


def serial_vector_rate(env_id: str, n: int) -> VectorRate:
    """A :class:`VectorRate` whose env steps on one thread; numba's thread count is restored
    after (a vector env keeps the count it was made with)."""
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return VectorRate(env_id, n)
    finally:
        numba.set_num_threads(threads)


class PinnedRate:
    """``meter`` run with the calling thread pinned to ``cpu`` (its CPU set restored after):
    a one-thread meter steps on that CPU alone."""

    def __init__(self, meter: Callable[[float], float], cpu: int) -> None:
        self.meter, self.cpu = meter, cpu

    def __call__(self, seconds: float) -> float:
        cpus = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {self.cpu})
        try:
            return self.meter(seconds)
        finally:
            os.sched_setaffinity(0, cpus)


def first_two_cpus() -> list[int]:
    """The first two CPUs the calling thread may run on ([] where that cannot be set or
    read)."""
    if not hasattr(os, "sched_setaffinity"):
        return []
    cpus = sorted(os.sched_getaffinity(0))
    return cpus[:2] if len(cpus) >= 2 else []


#: (a, b) of the FMA meter's chains x ← a x + b: they stay finite and normal for any count.
FMA_AB = (0.999999, 1e-7)


@njit(fastmath={"contract"}, cache=True)
def _fma_chains(n: int, a: float, b: float) -> float:
    """``n`` rounds of 16 independent FMA chains held in registers: bound by the FMA units
    alone (no memory traffic, no branches)."""
    x0 = x1 = x2 = x3 = x4 = x5 = x6 = x7 = 1.0
    y0 = y1 = y2 = y3 = y4 = y5 = y6 = y7 = 2.0
    for _ in range(n):
        x0, x1, x2, x3 = x0 * a + b, x1 * a + b, x2 * a + b, x3 * a + b
        x4, x5, x6, x7 = x4 * a + b, x5 * a + b, x6 * a + b, x7 * a + b
        y0, y1, y2, y3 = y0 * a + b, y1 * a + b, y2 * a + b, y3 * a + b
        y4, y5, y6, y7 = y4 * a + b, y5 * a + b, y6 * a + b, y7 * a + b
    return x0 + x1 + x2 + x3 + x4 + x5 + x6 + x7 + y0 + y1 + y2 + y3 + y4 + y5 + y6 + y7


@njit(parallel=True, cache=True)
def _fma_parallel(n: int, a: float, b: float, chunks: int) -> float:
    """:func:`_fma_chains` once per chunk, the chunks over numba's threads."""
    out = np.zeros(chunks)
    for c in prange(chunks):
        out[c] = _fma_chains(n, a, b)
    return out.sum()


class FMARate:
    """FMA rounds/s of :func:`_fma_chains` on one thread (``threads`` 0: a plain call) or in
    ``threads`` chunks over numba's threads: the machine's own thread scaling, free of this
    package's memory traffic and of the fork/join (~7 ms a chunk)."""

    ROUNDS = 2_000_000

    def __init__(self, threads: int) -> None:
        self.threads = threads
        self(0.0)

    def __call__(self, seconds: float) -> float:
        calls, start = 0, time.perf_counter()
        while True:
            if self.threads:
                _fma_parallel(self.ROUNDS, *FMA_AB, self.threads)
            else:
                _fma_chains(self.ROUNDS, *FMA_AB)
            calls += 1
            if time.perf_counter() - start >= seconds:
                return calls * max(self.threads, 1) * self.ROUNDS / (time.perf_counter()
                                                                     - start)


class PPORate:
    """Wall-clock env-steps/s of SB3 PPO learning on an env (``n_envs`` copies), with
    train_sb3's default PPO settings and the same VecMonitor + VecNormalize wrappers."""

    def __init__(self, env_id: str, n_envs: int = 16, steps: int = 4096) -> None:
        import torch
        from stable_baselines3 import PPO
        from stable_baselines3.common.env_util import make_vec_env as sb3_make_vec_env
        from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

        from afo_gym.commands.train import default_algo_kwargs
        from afo_gym.envs.sb3 import SB3VecEnv

        torch.set_num_threads(1)
        torch.set_flush_denormal(True)
        venv = SB3VecEnv(env_id, num_envs=n_envs, seed=0) if env_id.startswith("AFO") \
            else sb3_make_vec_env(env_id, n_envs=n_envs, seed=0)
        venv = VecNormalize(VecMonitor(venv))
        self.model = PPO("MlpPolicy", venv, seed=0, verbose=0,
                         **default_algo_kwargs("PPO", n_envs))
        self.steps = steps
        self.model.learn(self.steps)  # warm-up

    def __call__(self, seconds: float) -> float:
        start = time.perf_counter()
        self.model.learn(self.steps, reset_num_timesteps=False)
        return self.steps / (time.perf_counter() - start)


def verdict(res: dict, key: str) -> str:
    """"met" or "MISSED": whether the ratio ``res[key]`` reaches its target."""
    return "met" if res[key] >= TARGETS[key][1] else "MISSED"


def parser() -> argparse.ArgumentParser:
    p = command_parser(__name__, __doc__)
    p.add_argument("--seconds", type=positive_float, default=0.3,
                   help="measuring time per figure and round")
    p.add_argument("--rounds", type=positive_int, default=15,
                   help="interleaved rounds; each figure is the median over them")
    p.add_argument("--ppo", action="store_true",
                   help="also time SB3 PPO learning on AFO-HalfCar-v0 against Pendulum-v1 "
                        "(needs the sb3 extra; 4096 steps per figure and round)")
    return p


def main(argv: list[str] | None = None) -> dict:
    args = parser().parse_args(argv)
    # Each figure is measured right after the one it is compared with (the same slow or
    # fast spell of a shared machine hits both), and every ratio is the median of the
    # per-round ratios.
    meters = {"pendulum": SingleRate("Pendulum-v1"), "half_car": SingleRate("AFO-HalfCar-v0"),
              "half_car_t15": SingleRate("AFO-HalfCar-v0", **STIFF)}
    for n in (256, 16, 1):
        meters[f"half_car_vec_{n}"] = VectorRate("AFO-HalfCar-v0", n)
    threads = numba.get_num_threads()
    meters["half_car_vec_256_serial"] = serial_vector_rate("AFO-HalfCar-v0", 256)
    cpus = first_two_cpus()
    for k, cpu in enumerate(cpus):
        meters[f"half_car_vec_256_cpu{k}"] = PinnedRate(meters["half_car_vec_256_serial"], cpu)
    meters["mass_spring_damper"] = SingleRate("AFO-MassSpringDamper-v0")
    meters["fma_serial"], meters["fma"] = FMARate(0), FMARate(threads)
    if args.ppo:
        meters["ppo_pendulum"] = PPORate("Pendulum-v1")
        meters["ppo_half_car"] = PPORate("AFO-HalfCar-v0")
    samples: dict[str, list[float]] = {k: [] for k in meters}
    for _ in tqdm(range(args.rounds), desc="bench-envs", unit="round",
                  disable=args.no_progress):
        for key, meter in meters.items():
            samples[key].append(meter(args.seconds))
    res: dict = {"numba_threads": threads, "rounds": args.rounds, "seconds": args.seconds,
                 "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"), "samples": samples}
    res.update({k: float(np.median(v)) for k, v in samples.items()})

    def ratio(key: str, ref: str) -> tuple[float, float, float]:
        r = np.array(samples[key]) / np.array(samples[ref])
        return tuple(float(q) for q in np.percentile(r, [50, 25, 75]))

    print(f"numba threads: {threads}, OMP_WAIT_POLICY={res['omp_wait_policy']} (how idle "
          "threads wait between steps: BENCHMARKS.md §2)")
    print(f"{'figure (median of ' + str(args.rounds) + ' rounds)':<38}{'steps/s':>12}"
          f"{'ratio':>8}  (quartiles of the per-round ratio)")
    print(f"{'Pendulum-v1 (gym.make)':<38}{res['pendulum']:>12,.0f}{1.0:>8.2f}")
    rows = [("half_car", "AFO-HalfCar-v0 (gym.make)", "pendulum", "× Pendulum"),
            ("half_car_t15", "AFO-HalfCar-v0, T1.5 (gym.make)", "half_car", "× T1.1 env"),
            ("mass_spring_damper", "AFO-MassSpringDamper-v0 (gym.make)", "pendulum",
             "× Pendulum")]
    rows += [(f"half_car_vec_{n}", f"AFO-HalfCar-v0 vector N={n}", "half_car", "× single env")
             for n in (1, 16, 256)]
    rows += [("half_car_vec_256_serial", "AFO-HalfCar-v0 vector N=256, 1 thread", "half_car",
              "× single env"),
             ("half_car_vec_256", f"AFO-HalfCar-v0 vector N=256, {threads} threads",
              "half_car_vec_256_serial", "× 1 thread"),
             ("half_car_vec_256", "AFO-HalfCar-v0 vector N=256", "pendulum", "× Pendulum"),
             ("fma", f"FMA-bound loop, {threads} threads", "fma_serial", "× 1 thread")]
    if cpus:
        rows += [("half_car_vec_256_cpu0", f"vector N=256, 1 thread, on CPU {cpus[0]}",
                  "half_car_vec_256_cpu0", "(reference)"),
                 ("half_car_vec_256_cpu1", f"vector N=256, 1 thread, on CPU {cpus[1]}",
                  "half_car_vec_256_cpu0", f"× on CPU {cpus[0]}")]
    if args.ppo:
        rows += [("ppo_pendulum", "PPO on Pendulum-v1", "ppo_pendulum", "(reference)"),
                 ("ppo_half_car", "PPO on AFO-HalfCar-v0", "ppo_pendulum", "× PPO Pendulum")]
    for key, label, ref, unit in rows:
        mid, lo, hi = ratio(key, ref)
        res[f"{key}_vs_{ref}"] = mid
        print(f"{label:<38}{res[key]:>12,.0f}{mid:>8.2f}  {unit} ({lo:.2f}–{hi:.2f})")
    res["vec256_vs_pendulum"] = res["half_car_vec_256_vs_pendulum"]
    res["vec256_vs_single"] = res["half_car_vec_256_vs_half_car"]
    res["vec256_thread_scaling"] = res["half_car_vec_256_vs_half_car_vec_256_serial"]
    res["machine_thread_scaling"] = res["fma_vs_fma_serial"]
    res["pinned_cpus"] = cpus
    if cpus:
        res["second_cpu_vs_first"] = res["half_car_vec_256_cpu1_vs_half_car_vec_256_cpu0"]
    res["t15_vs_t11"] = res["half_car_t15_vs_half_car"]
    res["msd_vs_pendulum"] = res["mass_spring_damper_vs_pendulum"]
    if args.ppo:
        res["ppo_vs_pendulum"] = res["ppo_half_car_vs_ppo_pendulum"]
    print("targets:")
    for key, (what, target) in TARGETS.items():
        if key in res:
            print(f"  {what} ≥ {target:g}: {res[key]:.2f} ({verdict(res, key)})")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_envs.json").write_text(json.dumps(res, indent=2) + "\n")
    print(f"-> {args.out / 'bench_envs.json'}")
    return res
