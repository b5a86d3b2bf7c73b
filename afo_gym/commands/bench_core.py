"""Benchmark the compiled plant+observer core against the dense numpy reference.

Prints (1) the cost per RK4 substep of the half-car step (4 subsystems × 6561 rules) for the
dense reference (:mod:`afo_gym._reference`) and the compiled core, their ratio (the median of
``--rounds`` rounds, each measuring both back to back) and the largest difference between the
two trajectories; (2) the cost of the same step with five triangles per input (390 625 rules)
against three, likewise paired; (3) the wall time of every reproduction case
(``simulate_example1/2``, adaptation on and off) with the first-call JIT time apart.
Writes the numbers to ``bench_core.json`` in ``--out``.

    afo-gym bench-core [--steps 400] [--rounds 5] [--cold-jit] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from tqdm import tqdm

from afo_gym._reference import DenseReference
from afo_gym.commands import command_parser
from afo_gym.control import Controller
from afo_gym.paper import (
    EXAMPLE2_NOISE_STD,
    example2_observer,
    simulate_example1,
    simulate_example2,
)
from afo_gym.plants import half_car
from afo_gym.roads import BumpRoad
from afo_gym.sim import Simulator, sensor_noise

DT = 1e-3
#: Targets: the compiled core against the dense step; five triangles per input against three.
TARGET_SPEEDUP, TARGET_MF_RATIO = 400.0, 2.0
REPRO_CASES = (
    ("ex1", lambda ad: simulate_example1(adaptation=ad)),
    ("ex2 passive", lambda ad: simulate_example2("passive", adaptation=ad)),
    ("ex2 law on x", lambda ad: simulate_example2("backstepping", "true", adaptation=ad)),
    ("ex2 law on x, noise", lambda ad: simulate_example2("backstepping", "true",
                                                         EXAMPLE2_NOISE_STD, adaptation=ad)),
    ("ex2 law on x_hat", lambda ad: simulate_example2("backstepping", "estimate",
                                                      adaptation=ad)),
)
_COLD = ("import time; t = time.perf_counter(); from afo_gym.paper import simulate_example1; "
         "simulate_example1(t_final=1e-3); print(time.perf_counter() - t)")


def _problem(n_steps: int):
    """Half-car, law (46) on x̂, noise, a bump inside the window, x̂(0) ≠ x(0)."""
    rng = np.random.default_rng(0)
    road = BumpRoad(amplitude=0.05, front_start=0.02, rear_start=0.2, duration=0.1).sample(
        np.arange(2 * n_steps + 3) * DT / 2)
    x0 = np.zeros(8)
    xh0 = rng.normal(size=8) * 0.005
    noise = sensor_noise(rng, n_steps, 1, 4, EXAMPLE2_NOISE_STD, DT)
    return half_car.SPEC, example2_observer(), Controller.backstepping(
        feedback="estimate"), x0, xh0, road, noise


def _core_time(sim: Simulator, ctrl: Controller, x0, xh0, road, noise, repeats: int) -> float:
    """Median wall time of ``repeats`` runs of the core over the problem from its start."""
    times = []
    for _ in range(repeats):
        sim.reset(x0, xh0, road=road[None])
        start = time.perf_counter()
        sim.advance(noise.shape[0], controller=ctrl, noise=noise)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def bench_step(n_steps: int, repeats: int = 20, rounds: int = 5) -> dict[str, float]:
    """Per-substep cost of the dense reference and the compiled core (paired rounds), and
    the agreement of the two trajectories."""
    plant, obs, ctrl, x0, xh0, road, noise = _problem(n_steps)
    ref = DenseReference(plant, obs, DT, "rk4")
    sim = Simulator(plant, obs, 1, DT, "rk4")
    sim.reset(x0, xh0, road=road[None])
    sim.advance(2, controller=ctrl, noise=noise[:2])  # make sure the core is compiled
    traj_x, traj_xh = np.empty((n_steps, 8)), np.empty((n_steps, 8))
    t_ref, t_core = [], []
    for _ in range(rounds):
        ref.reset(x0, xh0, road=road)
        start = time.perf_counter()
        for step in range(n_steps):
            ref.step(ref.control(ctrl, ref.u), noise[step, 0])
            traj_x[step], traj_xh[step] = ref.x, ref.x_hat
        t_ref.append(time.perf_counter() - start)
        t_core.append(_core_time(sim, ctrl, x0, xh0, road, noise, repeats))
    sim.reset(x0, xh0, road=road[None])
    rec = sim.advance(n_steps, controller=ctrl, noise=noise, record_every=1)
    core_x = np.vstack([rec.x[1:, 0], sim.x])  # states after each step, like traj_*
    core_xh = np.vstack([rec.x_hat[1:, 0], sim.x_hat])
    theta_ref = ref.theta(ref.x, ref.x_hat, ref.I, sim.u[0], np.zeros(4))[0]
    theta_core = sim.theta()[0]
    per_ref = float(np.median(t_ref)) / n_steps  # one RK4 step of dt (4 stage evaluations)
    per_core = float(np.median(t_core)) / n_steps
    return {
        "steps": n_steps, "rounds": rounds, "ref_s_per_substep": per_ref,
        "core_s_per_substep": per_core,
        "ratio": float(np.median(np.array(t_ref) / np.array(t_core))),
        "rounds_s": {"reference": t_ref, "core": t_core},
        "core_s_per_simulated_s": per_core / DT, "ref_s_per_simulated_s": per_ref / DT,
        "max_abs_diff_x": float(np.abs(core_x - traj_x).max()),
        "max_abs_diff_x_hat": float(np.abs(core_xh - traj_xh).max()),
        "max_abs_diff_theta_final": float(np.abs(theta_core - theta_ref).max()),
        "max_abs_x_hat": float(np.abs(traj_xh).max()),
    }


def bench_memberships(n_steps: int, repeats: int = 20, rounds: int = 5) -> dict[str, float]:
    """Per-substep cost of the core with five triangles per input against three (paired)."""
    plant, obs, ctrl, x0, xh0, road, noise = _problem(n_steps)
    sims = {m: Simulator(plant, half_car.default_observer(m=m), 1, DT, "rk4") for m in (3, 5)}
    for sim in sims.values():
        _core_time(sim, ctrl, x0, xh0, road, noise[:2], 1)  # compile / warm up
    times: dict[int, list[float]] = {3: [], 5: []}
    for _ in range(rounds):
        for m, sim in sims.items():
            times[m].append(_core_time(sim, ctrl, x0, xh0, road, noise, repeats))
    return {"rules_3": sims[3].observer.grid.n_rules, "rules_5": sims[5].observer.grid.n_rules,
            "s_per_substep_3": float(np.median(times[3])) / n_steps,
            "s_per_substep_5": float(np.median(times[5])) / n_steps,
            "ratio": float(np.median(np.array(times[5]) / np.array(times[3])))}


def bench_cases(progress: bool = True) -> dict[str, float]:
    """Warm-up time (every case once: JIT compile or cache load), then the wall time of each
    reproduction call."""
    out: dict[str, float] = {}
    start = time.perf_counter()
    for _, call in REPRO_CASES:  # every core variant the cases use (plant, controller)
        call(True)
    out["jit_first_call_s"] = time.perf_counter() - start
    runs = [(name, call, ad) for name, call in REPRO_CASES for ad in (True, False)]
    for name, call, ad in tqdm(runs, desc="reproduction cases", unit="run",
                               disable=not progress):
        start = time.perf_counter()
        res = call(ad)
        out[f"{name} (adaptation {'on' if ad else 'off'})"] = time.perf_counter() - start
        assert res.status == 0, name
    out["sum_cases_s"] = sum(v for k, v in out.items() if k != "jit_first_call_s")
    return out


def cold_jit() -> float:
    """JIT compile time from an empty numba cache, measured in a subprocess."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        done = subprocess.run([sys.executable, "-c", _COLD], env=env, check=True,
                              capture_output=True, text=True)
    return float(done.stdout.strip().splitlines()[-1])


def parser() -> argparse.ArgumentParser:
    p = command_parser(__name__, __doc__)
    p.add_argument("--steps", type=int, default=400,
                   help="RK4 steps of 1 ms benchmarked (dense reference and compiled core)")
    p.add_argument("--rounds", type=int, default=5,
                   help="paired rounds; each ratio is the median of the per-round ratios")
    p.add_argument("--cold-jit", action="store_true",
                   help="also time a compile from an empty numba cache (in a subprocess; "
                        "about a minute)")
    return p


def main(argv: list[str] | None = None) -> dict:
    p = parser()
    args = p.parse_args(argv)
    if args.steps < 1 or args.rounds < 1:
        p.error("--steps and --rounds must be >= 1")

    cases = bench_cases(not args.no_progress)
    step = bench_step(args.steps, rounds=args.rounds)
    mfs = bench_memberships(args.steps, rounds=args.rounds)
    result = {"step": step, "memberships": mfs, "cases": cases,
              "threads": int(os.cpu_count() or 1)}
    if args.cold_jit:
        result["cold_jit_s"] = cold_jit()

    print(f"Half-car observer+plant, RK4 dt = {DT:g} s, {args.steps} steps "
          f"(4 subsystems x 6561 rules, law 46 on x_hat, noise, bump)")
    print(f"  dense numpy reference : {step['ref_s_per_substep'] * 1e6:10.1f} us/substep "
          f"({step['ref_s_per_simulated_s']:.3g} s per simulated s)")
    print(f"  compiled core         : {step['core_s_per_substep'] * 1e6:10.2f} us/substep "
          f"({step['core_s_per_simulated_s']:.3g} s per simulated s)")
    verdict = "met" if step["ratio"] >= TARGET_SPEEDUP else "MISSED"
    print(f"  speed-up              : {step['ratio']:10.0f} x   (median of {args.rounds} paired "
          f"rounds; target >= {TARGET_SPEEDUP:g} x: {verdict})")
    print(f"  max |diff| over window: x {step['max_abs_diff_x']:.2e}, x_hat "
          f"{step['max_abs_diff_x_hat']:.2e} (|x_hat| <= {step['max_abs_x_hat']:.2g}), "
          f"final theta {step['max_abs_diff_theta_final']:.2e}")
    verdict = "met" if mfs["ratio"] <= TARGET_MF_RATIO else "MISSED"
    print(f"  five triangles per input ({mfs['rules_5']} rules): "
          f"{mfs['s_per_substep_5'] * 1e6:.2f} us/substep, {mfs['ratio']:.2f} x three "
          f"({mfs['rules_3']} rules; target <= {TARGET_MF_RATIO:g} x: {verdict})")
    print()
    print(f"{'reproduction case':<42}{'wall (s)':>10}")
    print("-" * 52)
    for name, value in cases.items():
        if name not in ("jit_first_call_s", "sum_cases_s"):
            print(f"{name:<42}{value:>10.3f}")
    print("-" * 52)
    verdict = "met" if cases["sum_cases_s"] <= 5.0 else "MISSED"
    print(f"{'sum':<42}{cases['sum_cases_s']:>10.3f}   (target <= 5 s: {verdict})")
    print(f"{'warm-up: JIT compile / cache load + 1 run each':<42}"
          f"{cases['jit_first_call_s']:>10.3f}")
    if "cold_jit_s" in result:
        print(f"{'JIT compile from an empty cache':<42}{result['cold_jit_s']:>10.3f}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_core.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"-> {args.out / 'bench_core.json'}")
    return result
