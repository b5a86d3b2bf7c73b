"""The price of estimation on stock tasks: SAC fed the truth, the AFO, finite differences.

``afo-gym wrapped train`` trains and evaluates one SB3 agent per task × variant × seed:

* ``true``: the stock env (actions normalised), the agent sees the true state;
* ``afo``: the registered ``AFO-*`` task (the adaptive fuzzy observer's estimate);
* ``fd``: :class:`~afo_gym.wrappers.finite_difference.FiniteDifference`, velocities as
  backward differences of the measured positions (what a user writes by hand);
* ``afo-frozen``: the AFO task with ``adaptation=False`` (θ ≡ θ₀ = 0).

Each run writes ``OUT/<task>/<variant>/seed<k>/`` (``model.zip``, ``result.json``: the
evaluation returns on fixed test seeds, the RMS error of the estimated derivatives, wall
times); a finished run is skipped when the command is run again.  ``report`` gathers them into
``OUT/summary.md`` (mean ± std over seeds of each seed's mean return).  ``bench`` measures the
step cost of each task through ``gym.make`` relative to its stock env through ``gym.make``
(interleaved rounds in one process: the ratio of the fastest rounds, and the median of the
per-round ratios).  ``--smoke`` does all three in seconds.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from afo_gym.commands import command_parser, load_sb3, positive_int, seed_list
from afo_gym.observer import chain_starts
from afo_gym.wrappers import tasks
from afo_gym.wrappers.finite_difference import FiniteDifference

TASKS = {"pendulum": "AFO-Pendulum-v0", "mountain-car": "AFO-MountainCarContinuous-v0",
         "inverted-pendulum": "AFO-InvertedPendulum-v0"}
VARIANTS = ("true", "afo", "fd", "afo-frozen")
#: SAC budgets (steps, settings) sized for a shared 2-core machine: 64×64 networks; rl-zoo3's
#: learning rate for Pendulum; for MountainCarContinuous rl-zoo3's gSDE settings (state-
#: dependent exploration, what makes SAC find the goal at all) with a batch of 256.
BUDGETS: dict[str, tuple[int, dict[str, Any]]] = {
    "AFO-Pendulum-v0": (8_000, dict(learning_rate=1e-3, policy_kwargs=dict(net_arch=[64, 64]))),
    "AFO-MountainCarContinuous-v0": (8_000, dict(
        learning_rate=3e-4, buffer_size=50_000, batch_size=256, ent_coef=0.1, train_freq=32,
        gradient_steps=32, gamma=0.9999, tau=0.01, learning_starts=0, use_sde=True,
        policy_kwargs=dict(log_std_init=-3.67, net_arch=[64, 64]))),
    "AFO-InvertedPendulum-v0": (8_000, dict(policy_kwargs=dict(net_arch=[64, 64]))),
}
#: Settings of a smoke run (seconds): a few SAC updates, short evaluation episodes.
SMOKE = dict(steps=64, learning_starts=32, batch_size=32, eval_episodes=1, eval_steps=30)
#: Seeds of the evaluation episodes (never used in training).
TEST_SEED = 10_000


def available_tasks() -> list[str]:
    """The task ids whose stock env can be built here (MuJoCo's needs ``mujoco``)."""
    mujoco = importlib.util.find_spec("mujoco") is not None
    return [t for t in TASKS.values() if mujoco or t != "AFO-InvertedPendulum-v0"]


def make_env(task: str, variant: str, max_episode_steps: int | None = None) -> gym.Env:
    """The env of one variant of ``task`` (module docstring), with the task's time limit."""
    steps = max_episode_steps or gym.spec(task).max_episode_steps
    if variant == "afo":
        return gym.make(task, max_episode_steps=steps)
    if variant == "afo-frozen":
        return gym.make(task, max_episode_steps=steps, adaptation=False)
    env = tasks.stock_env(task)
    if variant == "fd":
        design = tasks.DESIGNS[task]
        env = FiniteDifference(env, design["measure"], design["state"],
                               design.get("orders", 2), design.get("control_period"))
    elif variant != "true":
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    return gym.wrappers.TimeLimit(env, steps)


def derivative_columns(task: str) -> list[int]:
    """Indices of the estimated states (all but each chain's first) in the observer's x."""
    orders = tasks.DESIGNS[task].get("orders", 2)
    orders = [orders] * len(tasks.DESIGNS[task]["measure"]) if isinstance(orders, int) \
        else list(orders)
    starts = set(chain_starts(orders).tolist())
    return [i for i in range(sum(orders)) if i not in starts]


def evaluate(model: Any, task: str, variant: str, episodes: int,
             max_episode_steps: int | None = None) -> dict[str, Any]:
    """Deterministic returns on the test seeds, and the RMS error of the estimated
    derivatives over those episodes (None on the true state)."""
    env = make_env(task, variant, max_episode_steps)
    cols = derivative_columns(task)
    returns, sq, count = [], np.zeros(len(cols)), 0
    for e in range(episodes):
        obs, info = env.reset(seed=TEST_SEED + e)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            done = terminated or truncated
            if "estimation_error" in info:
                sq += np.asarray(info["estimation_error"])[cols] ** 2
                count += 1
        returns.append(total)
    env.close()
    rms = np.sqrt(sq / count).tolist() if count else None
    return {"returns": returns, "mean_return": float(np.mean(returns)),
            "rms_derivative_error": rms}


def progress(bar: tqdm) -> Any:
    """An SB3 callback advancing ``bar`` by one per environment step."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Progress(BaseCallback):
        def _on_step(self) -> bool:
            bar.update(1)
            return True
    return Progress()


def train_one(task: str, variant: str, seed: int, out: Path, bar: tqdm, smoke: bool,
              episodes: int, steps: int | None) -> dict[str, Any]:
    """Train, save and evaluate one run; returns (and writes) its result."""
    load_sb3("wrapped")
    import torch
    from stable_baselines3 import SAC

    torch.set_num_threads(1)
    budget, hyper = BUDGETS[task]
    hyper = dict(hyper)
    eval_steps = None
    if smoke:
        budget, eval_steps = SMOKE["steps"], SMOKE["eval_steps"]
        hyper.update(learning_starts=SMOKE["learning_starts"], batch_size=SMOKE["batch_size"])
    budget = steps or budget
    run = out / task / variant / f"seed{seed}"
    run.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    model = SAC("MlpPolicy", make_env(task, variant, eval_steps), seed=seed, device="cpu",
                verbose=0, **hyper)
    model.learn(budget, callback=progress(bar))
    train_s = time.perf_counter() - t0
    model.save(run / "model.zip")
    t1 = time.perf_counter()
    result = {"task": task, "variant": variant, "seed": seed, "algo": "SAC", "steps": budget,
              "hyperparameters": {k: repr(v) for k, v in hyper.items()},
              **evaluate(model, task, variant, episodes, eval_steps),
              "train_wall_s": train_s, "eval_wall_s": time.perf_counter() - t1,
              "eval_episodes": episodes, "machine": platform.processor() or platform.machine()}
    (run / "result.json").write_text(json.dumps(result, indent=1))
    return result


def train(args: argparse.Namespace) -> None:
    runs = [(t, v, s) for t in args.tasks for v in args.variants for s in args.seeds
            if args.force or not (args.out / t / v / f"seed{s}" / "result.json").exists()]
    total = sum(args.steps or (SMOKE["steps"] if args.smoke else BUDGETS[t][0])
                for t, _, _ in runs)
    with tqdm(total=total, desc="training", unit="step", disable=args.no_progress) as bar:
        for task, variant, seed in runs:
            bar.set_postfix_str(f"{task} {variant} seed {seed}")
            r = train_one(task, variant, seed, args.out, bar, args.smoke, args.eval_episodes,
                          args.steps)
            tqdm.write(f"{task} {variant} seed {seed}: return {r['mean_return']:.1f} "
                       f"({r['train_wall_s']:.0f} s)")


def summary(out: Path) -> str:
    """The Markdown tables of every finished run under ``out``."""
    results = [json.loads(p.read_text()) for p in sorted(out.glob("*/*/seed*/result.json"))]
    lines = []
    for task in dict.fromkeys(r["task"] for r in results):
        rows = [r for r in results if r["task"] == task]
        lines += [f"### {task}", "",
                  "| variant | return (mean ± std over seeds) | per-seed mean returns | "
                  "RMS error of the estimated derivatives | train wall time per run (s) |",
                  "|---|---|---|---|---|"]
        for variant in VARIANTS:
            vr = sorted((r for r in rows if r["variant"] == variant), key=lambda r: r["seed"])
            if not vr:
                continue
            means = np.array([r["mean_return"] for r in vr])
            errs = [r["rms_derivative_error"] for r in vr if r["rms_derivative_error"]]
            err = "—" if not errs else ", ".join(f"{v:.3g}" for v in np.mean(errs, axis=0))
            lines.append(f"| {variant} | {means.mean():.1f} ± {means.std():.1f} | "
                         f"{', '.join(f'{m:.1f}' for m in means)} (seeds "
                         f"{', '.join(str(r['seed']) for r in vr)}) | {err} | "
                         f"{np.mean([r['train_wall_s'] for r in vr]):.0f} |")
        first = rows[0]
        lines += ["", f"SAC, {first['steps']} steps, {first['eval_episodes']} evaluation "
                      f"episodes per seed (test seeds {TEST_SEED}…).", ""]
    return "\n".join(lines)


def report(args: argparse.Namespace) -> None:
    text = summary(args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "summary.md").write_text(text + "\n")
    print(text)


def step_cost(env: gym.Env, n: int) -> float:
    """Seconds per step of ``env`` over ``n`` steps of a fixed action (resets not timed)."""
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, env.action_space.dtype)
    total, t0 = 0.0, time.perf_counter()
    for _ in range(n):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            total += time.perf_counter() - t0
            env.reset()
            t0 = time.perf_counter()
    return (total + time.perf_counter() - t0) / n


#: Bench: each task as registered, and with 9 triangles per fuzzy input (many more rules,
#: the same 2^p active ones: the cost must not grow).
BENCH_GRIDS = ({}, {"memberships": 9})


def bench(args: argparse.Namespace) -> list[dict[str, Any]]:
    """Per task (and grid): the step cost through gym.make, relative to the stock env's
    (module docstring).  Two estimates of the ratio: the median of the per-round ratios, and
    the ratio of the fastest rounds (the least disturbed by other load on the machine)."""
    rows = []
    for task, grid in ((t, g) for t in args.tasks for g in BENCH_GRIDS):
        pair = (gym.make(task, **grid), gym.make(tasks.STOCK[task]))
        for env in pair:
            step_cost(env, args.bench_steps)  # warm up (compilation, caches)
        times = np.zeros((args.rounds, 2))
        for r in tqdm(range(args.rounds), desc=f"bench {task}", leave=False,
                      disable=args.no_progress):
            for j in (0, 1) if r % 2 == 0 else (1, 0):
                times[r, j] = step_cost(pair[j], args.bench_steps)
        ratio = times[:, 0] / times[:, 1]
        fuzzy = pair[0].get_wrapper_attr("observer").grid
        rows.append({"task": task, "stock": tasks.STOCK[task], "rules": fuzzy.n_rules,
                     "active_rules": fuzzy.n_active,
                     "substeps": pair[0].get_wrapper_attr("front").bank.substeps,
                     "wrapped_us": float(times[:, 0].min() * 1e6),
                     "stock_us": float(times[:, 1].min() * 1e6),
                     "ratio_fastest": float(times[:, 0].min() / times[:, 1].min()),
                     "ratio_median": float(np.median(ratio)),
                     "ratio_quartiles": np.percentile(ratio, [25, 75]).tolist()})
    lines = ["| task | rules (active) | RK4 steps per env step | step via gym.make (µs) | "
             "stock env step via gym.make (µs) | ratio of the fastest rounds | median ratio "
             "of the rounds (IQR) |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['task']} over {r['stock']} | {r['rules']} ({r['active_rules']}) | "
              f"{r['substeps']} | {r['wrapped_us']:.1f} | {r['stock_us']:.1f} | "
              f"{r['ratio_fastest']:.2f} | {r['ratio_median']:.2f} "
              f"({r['ratio_quartiles'][0]:.2f}–{r['ratio_quartiles'][1]:.2f}) |" for r in rows]
    text = "\n".join(lines)
    load = f"{os.getloadavg()[0]:.1f}" if hasattr(os, "getloadavg") else "n/a"
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench.md").write_text(text + f"\n\n{args.rounds} interleaved rounds of "
                                       f"{args.bench_steps} steps (times: the fastest round); "
                                       f"load average {load} on {os.cpu_count()} CPUs.\n")
    (args.out / "bench.json").write_text(json.dumps(rows, indent=1))
    print(text)
    return rows


def _names(value: str, table: dict[str, str] | Sequence[str], what: str) -> list[str]:
    out = []
    for name in value.split(","):
        name = name.strip()
        full = table.get(name, name) if isinstance(table, dict) else name
        valid = list(table.values()) if isinstance(table, dict) else list(table)
        if full not in valid:
            raise argparse.ArgumentTypeError(f"unknown {what} {name!r}; choose from "
                                             f"{list(table)}")
        out.append(full)
    return out


def parser() -> argparse.ArgumentParser:
    p = command_parser(__name__, __doc__)
    p.add_argument("action", nargs="?", default="train", choices=("train", "report", "bench"),
                   help="train (and evaluate) the runs, gather their tables, or measure the "
                        "step cost (default: train)")
    p.add_argument("--tasks", type=lambda v: _names(v, TASKS, "task"), default=None,
                   help=f"comma-separated, from {list(TASKS)} (default: those whose stock env "
                        "is installed)")
    p.add_argument("--variants", type=lambda v: _names(v, VARIANTS, "variant"),
                   default=list(VARIANTS), help="comma-separated, from " + ", ".join(VARIANTS))
    p.add_argument("--seeds", type=seed_list, default=(0, 1, 2),
                   help="comma-separated training seeds")
    p.add_argument("--steps", type=positive_int, default=None,
                   help="training steps per run (default: each task's budget, BUDGETS)")
    p.add_argument("--eval-episodes", type=positive_int, default=10,
                   help="evaluation episodes per run (test seeds 10000, 10001, …)")
    p.add_argument("--force", action="store_true", help="rerun runs that are finished")
    p.add_argument("--rounds", type=positive_int, default=60, help="bench: interleaved rounds")
    p.add_argument("--bench-steps", type=positive_int, default=100,
                   help="bench: steps per round")
    p.add_argument("--smoke", action="store_true",
                   help="seconds: one seed, a few steps, short episodes; then report and bench")
    return p


def main(argv: list[str] | None = None) -> None:
    args = parser().parse_args(argv)
    if args.tasks is None:
        args.tasks = available_tasks()
    if args.smoke:
        args.seeds, args.eval_episodes = args.seeds[:1], SMOKE["eval_episodes"]
        args.rounds, args.bench_steps = 3, 50
    if args.action == "train" or args.smoke:
        train(args)
    if args.action == "report" or args.smoke:
        report(args)
    if args.action == "bench" or args.smoke:
        bench(args)
