"""Learning curves of several train_sb3.py runs in one figure (for BENCHMARKS.md).

    python scripts/plot_learning_curves.py runs/ppo_estimate runs/ppo_true \
        --out docs/figures/learning_curves.png [--baseline -1270 --baseline-label passive]

Plots each run's EvalCallback mean return (± one standard deviation over its episodes).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def main(argv: list[str] | None = None) -> Path:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+", type=Path, help="folders written by train_sb3.py")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--baseline", type=float, default=None, help="a return to draw as a line")
    p.add_argument("--baseline-label", default="baseline")
    args = p.parse_args(argv)
    fig, ax = plt.subplots(figsize=(7, 4))
    for run in args.runs:
        path = run / "evaluations.npz"
        if not path.exists():
            p.error(f"{path} does not exist")
        data = np.load(path)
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
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=120)
    plt.close(fig)
    print(f"wrote {args.out}")
    return args.out


if __name__ == "__main__":
    main()
