"""Soak test: step each env a million times; steps/s, memory growth and non-finite counts.

    afo-gym soak [--steps 1000000] [--envs AFO-HalfCar-v0,AFO-MassSpringDamper-v0]
                 [--num-envs 16] [--smoke] [--out DIR]

Each env id runs twice: as a single env through ``gym.make`` and as the native vector env of
``--num-envs`` elements (``gym.make_vec``, NEXT_STEP autoreset), for ``--steps`` env-steps
each, with random actions of which one in ten is out of range [-1, 1], a reset whenever an
episode ends and seeds 0, 1, 2, ...  Reported per run: env-steps/s, resident memory (RSS)
after a warm-up tenth of the steps and at the end, its growth, the episodes, and the number of
non-finite values in observations, rewards and ``info`` (observations and rewards checked at
every step, ``info`` every ``--check-every`` steps and at every episode end).  The same
numbers go to ``soak.json`` and ``summary.md`` in ``--out`` (timings there too: a soak is a
measurement).  ``--smoke`` runs 2000 env-steps per env, what CI affords.  Exits with status
1 if a non-finite value was seen.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import afo_gym  # noqa: F401  (registers the envs)
from afo_gym.commands import command_parser

DEFAULT_ENVS = ("AFO-HalfCar-v0", "AFO-MassSpringDamper-v0")
SMOKE_STEPS = 2000


def rss_mib() -> float:
    """Resident memory of this process now (MiB): /proc/self/statm, else the peak."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * resource.getpagesize() / 2 ** 20
    except (OSError, ValueError, IndexError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 10


def count_nonfinite(*values: Any) -> int:
    """Non-finite floats in ``values`` (arrays, scalars or dicts of them)."""
    n = 0
    for v in values:
        if isinstance(v, dict):
            n += count_nonfinite(*(x for k, x in v.items() if not str(k).startswith("_")))
            continue
        a = np.asarray(v)
        if a.dtype.kind in "fc":
            n += int(a.size - np.count_nonzero(np.isfinite(a)))
    return n


def _actions(rng: np.random.Generator, shape: tuple[int, ...], n: int) -> np.ndarray:
    a = rng.uniform(-1.0, 1.0, (n, *shape))
    wild = rng.random(n) < 0.1
    a[wild] *= 3.0  # out of range: clipped by the env
    return a.astype(np.float32)


def soak_single(env_id: str, steps: int, check_every: int, bar: tqdm) -> dict[str, Any]:
    """``steps`` steps of ``gym.make(env_id)`` (module docstring)."""
    env = gym.make(env_id)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    acts = _actions(rng, env.action_space.shape, 4096)
    episodes, bad, warm, rss0 = 0, 0, max(1, steps // 10), rss_mib()
    start = time.perf_counter()
    for k in range(steps):
        obs, reward, terminated, truncated, info = env.step(acts[k % len(acts)])
        bad += count_nonfinite(obs, reward)
        if terminated or truncated or k % check_every == 0:
            bad += count_nonfinite(info)
        if terminated or truncated:
            episodes += 1
            env.reset(seed=episodes)
        if k + 1 == warm:
            rss0 = rss_mib()
        if k % 1000 == 999:
            bar.update(1000)
    elapsed = time.perf_counter() - start
    bar.update(steps % 1000)
    env.close()
    return _result(env_id, "single", steps, elapsed, rss0, episodes, bad)


def soak_vector(env_id: str, steps: int, num_envs: int, check_every: int, bar: tqdm
                ) -> dict[str, Any]:
    """About ``steps`` env-steps of ``gym.make_vec(env_id, num_envs)`` (NEXT_STEP)."""
    venv = gym.make_vec(env_id, num_envs=num_envs)
    rng = np.random.default_rng(0)
    venv.reset(seed=0)
    acts = _actions(rng, venv.action_space.shape, 256)
    calls = max(1, steps // num_envs)
    episodes, bad, warm, rss0 = 0, 0, max(1, calls // 10), rss_mib()
    start = time.perf_counter()
    for k in range(calls):
        obs, reward, terminated, truncated, info = venv.step(acts[k % len(acts)])
        bad += count_nonfinite(obs, reward)
        done = terminated | truncated
        if done.any() or k % check_every == 0:
            bad += count_nonfinite(info)
        episodes += int(done.sum())
        if k + 1 == warm:
            rss0 = rss_mib()
        bar.update(num_envs)
    elapsed = time.perf_counter() - start
    venv.close()
    return _result(env_id, f"vector x{num_envs}", calls * num_envs, elapsed, rss0, episodes,
                   bad)


def _result(env_id: str, kind: str, steps: int, elapsed: float, rss0: float, episodes: int,
            bad: int) -> dict[str, Any]:
    rss1 = rss_mib()
    return {"env": env_id, "kind": kind, "steps": steps, "seconds": round(elapsed, 3),
            "steps_per_s": round(steps / max(elapsed, 1e-9), 1),
            "rss_after_warmup_mib": round(rss0, 1), "rss_end_mib": round(rss1, 1),
            "rss_growth_mib": round(rss1 - rss0, 1), "episodes": episodes, "nonfinite": bad}


def summary(rows: list[dict[str, Any]]) -> str:
    """The Markdown table of the results."""
    lines = ["| env | kind | env-steps | env-steps/s | RSS after warm-up (MiB) | RSS growth "
             "(MiB) | episodes | non-finite |", "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['env']} | {r['kind']} | {r['steps']} | {r['steps_per_s']:.0f} | "
              f"{r['rss_after_warmup_mib']} | {r['rss_growth_mib']} | {r['episodes']} | "
              f"{r['nonfinite']} |" for r in rows]
    return "\n".join(lines) + "\n"


def parser() -> argparse.ArgumentParser:
    p = command_parser(__name__, __doc__)
    p.add_argument("--steps", type=int, default=1_000_000,
                   help="env-steps per env and front end")
    p.add_argument("--envs", default=",".join(DEFAULT_ENVS),
                   help="comma-separated env ids (registered afo_gym envs)")
    p.add_argument("--num-envs", type=int, default=16, help="elements of the vector env")
    p.add_argument("--check-every", type=int, default=100,
                   help="check info for non-finite values every this many steps")
    p.add_argument("--smoke", action="store_true",
                   help=f"{SMOKE_STEPS} env-steps per env and front end (CI)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    steps = SMOKE_STEPS if args.smoke else args.steps
    if steps < 1 or args.num_envs < 1 or args.check_every < 1:
        parser().error("--steps, --num-envs and --check-every must be >= 1")
    envs = [e.strip() for e in args.envs.split(",") if e.strip()]
    if not envs:
        parser().error("--envs: give at least one env id")
    for env_id in envs:
        if env_id not in gym.registry:
            parser().error(f"unknown env id {env_id!r}")
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    with tqdm(total=2 * steps * len(envs), unit="step", disable=args.no_progress,
              desc="soak") as bar:
        for env_id in envs:
            rows.append(soak_single(env_id, steps, args.check_every, bar))
            rows.append(soak_vector(env_id, steps, args.num_envs, args.check_every, bar))
    (args.out / "soak.json").write_text(json.dumps({"steps": steps, "results": rows},
                                                   indent=2) + "\n")
    text = summary(rows)
    (args.out / "summary.md").write_text(text)
    print(text, end="")
    bad = sum(r["nonfinite"] for r in rows)
    if bad:
        raise SystemExit(f"afo-gym soak: {bad} non-finite values (see {args.out / 'soak.json'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
