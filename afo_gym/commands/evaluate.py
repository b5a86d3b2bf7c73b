"""Score a saved SB3 policy next to the passive and backstepping baselines, same seeds.

    afo-gym evaluate --model runs/ppo_estimate --seeds 5 --out results/ppo
    afo-gym evaluate --model runs/ppo_estimate --scenarios bump,iso_C_25

The policy runs on its own env id and env_kwargs (settings.json, observe mode included);
``--scenarios`` (half-car only, names of :data:`agents.harness.SCENARIOS`) override the
road, noise and load.  The baselines see what the policy sees: backstepping is fed x̂, x or
(``observe="measurement"``) an EKF estimate; the mass–spring–damper has the passive baseline
only.  Prints the mean metrics per (scenario, controller) and writes one row per episode to
``evaluation.csv`` in ``--out``.  Needs the ``sb3`` extra (``pip install "afo-gym[sb3]"``).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from afo_gym.commands import command_parser, load_sb3, positive_int
from agents.harness import (
    SCENARIOS,
    ControllerFactory,
    backstepping,
    evaluate,
    passive,
    with_ekf,
)

HALF_CAR = "AFO-HalfCar-v0"
SHOWN = {HALF_CAR: ("return", "rms_heave_acc", "wk_rms_heave_acc", "rms_travel", "dtl_front",
                    "control_energy", "rms_estimation_error"),
         "AFO-MassSpringDamper-v0": ("return", "rms_regulation_error", "control_effort",
                                     "rms_estimation_error")}


def controllers(env_id: str, observe: str, policy: Any) -> dict[str, ControllerFactory]:
    """The policy and the baselines that see the same observation."""
    out: dict[str, ControllerFactory] = {"policy": lambda env: policy, "passive": passive}
    if env_id == HALF_CAR:
        out["backstepping"] = with_ekf(backstepping) if observe == "measurement" \
            else backstepping
    return out


def parser() -> argparse.ArgumentParser:
    p = command_parser(__name__, __doc__)
    p.add_argument("--model", type=Path, required=True, metavar="DIR",
                   help="folder written by afo-gym train")
    p.add_argument("--scenarios", type=lambda v: [s for s in v.split(",") if s], default=None,
                   help=f"comma-separated subset of {list(SCENARIOS)} (default: the model's "
                        "own env_kwargs)")
    p.add_argument("--seeds", type=int, default=3, help="episodes per row: seeds 0..N-1")
    p.add_argument("--max-episode-steps", type=positive_int, default=None,
                   help="cut every episode after this many steps (default: the env's length)")
    return p


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = parser()
    args = p.parse_args(argv)
    if args.scenarios == []:
        p.error("--scenarios: give at least one (or leave it out: the model's own env_kwargs)")
    bad = [s for s in args.scenarios or [] if s not in SCENARIOS]
    if bad:
        p.error(f"unknown scenario(s) {bad}; valid: {list(SCENARIOS)}")
    if args.seeds < 1:
        p.error("--seeds must be >= 1")
    return args


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    args = parse_args(argv)
    try:
        policy = load_sb3("evaluate").load_policy(args.model)
    except (OSError, ValueError) as e:
        raise SystemExit(f"afo-gym evaluate: --model {args.model}: {e}") from None
    env_id = policy.settings.get("env", HALF_CAR)
    base_kwargs = dict(policy.settings.get("env_kwargs", {}))
    if args.scenarios and env_id != HALF_CAR:
        raise SystemExit(f"--scenarios apply to {HALF_CAR} only, the model runs {env_id}")
    scenarios = {s: {**base_kwargs, **SCENARIOS[s]} for s in args.scenarios} \
        if args.scenarios else {"model": base_kwargs}
    observe = base_kwargs.get("observe", "estimate")
    seeds = list(range(args.seeds))
    cells = [(name, kw, c, factory) for name, kw in scenarios.items()
             for c, factory in controllers(env_id, observe, policy).items()]
    rows = [{"scenario": name, "controller": c, **m}
            for name, kw, c, factory in tqdm(cells, desc="evaluate", unit="row",
                                             disable=args.no_progress)
            for m in evaluate(env_id, kw, factory, seeds,
                              max_episode_steps=args.max_episode_steps)]
    shown = SHOWN[env_id]
    print(f"{args.model} ({policy.settings.get('algo')}, {env_id}, observe={observe}), "
          f"seeds {seeds}")
    print(f"{'scenario':<10} {'controller':<13}" + "".join(f" {m:>21}" for m in shown)
          + "  terminated")
    for name in scenarios:
        for c in controllers(env_id, observe, policy):
            sel = [r for r in rows if r["scenario"] == name and r["controller"] == c]
            print(f"{name:<10} {c:<13}" + "".join(
                f" {np.mean([r[m] for r in sel]):>21.4g}" for m in shown)
                + f"  {sum(r['terminated'] for r in sel)}/{len(sel)}")
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "evaluation.csv"
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    print(f"-> {path}")
    return rows
