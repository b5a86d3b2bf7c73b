"""Learning curves of several ``afo-gym train`` runs in one figure (for BENCHMARKS.md).

    afo-gym learning-curves runs/ppo_estimate runs/ppo_true --out docs/figures \
        [--baseline -1270 --baseline-label passive]

Plots each run's EvalCallback mean return (± one standard deviation over its episodes) into
``learning_curves.png`` in ``--out``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from afo_gym.commands import command_parser  # noqa: E402


def parser() -> argparse.ArgumentParser:
    p = command_parser(__name__, __doc__, progress=False)
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN",
                   help="folders written by afo-gym train (each with evaluations.npz)")
    p.add_argument("--baseline", type=float, default=None, help="a return to draw as a line")
    p.add_argument("--baseline-label", default="baseline", help="legend label of --baseline")
    return p


def main(argv: list[str] | None = None) -> Path:
    p = parser()
    args = p.parse_args(argv)
    if args.baseline is not None and not math.isfinite(args.baseline):
        p.error(f"--baseline must be a finite number, got {args.baseline}")
    missing = [str(run / "evaluations.npz") for run in args.runs
               if not (run / "evaluations.npz").exists()]
    if missing:
        p.error(f"RUN folders without evaluations.npz: {missing}")
    fig, ax = plt.subplots(figsize=(7, 4))
    for run in args.runs:
        data = np.load(run / "evaluations.npz")
        mean, std = data["results"].mean(axis=1), data["results"].std(axis=1)
        ax.plot(data["timesteps"], mean, label=run.name)
        ax.fill_between(data["timesteps"], mean - std, mean + std, alpha=0.2)
    if args.baseline is not None:
        ax.axhline(args.baseline, color="k", ls="--", lw=1, label=args.baseline_label)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation return (8 episodes)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "learning_curves.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"wrote {path}")
    return path
