"""The price of estimation: controllers × observers × scenarios × seeds on AFO-HalfCar-v0.

    afo-gym benchmark                          # full matrix, 3 seeds, 2 workers
    afo-gym benchmark --smoke --out /tmp/smoke # the CI subset, seconds
    afo-gym benchmark --models runs/ppo_estimate,runs/ppo_true
    afo-gym benchmark --backend ray --address auto   # the cells as tasks of a Ray cluster

Controllers: passive; law (46) fed the true state ("backstepping-true"), fed the estimate of
each observer ("backstepping-est", the EKF included); each SB3 model of ``--models`` likewise
(one fed y only when trained on ``observe="measurement"``).  Observers: the 15 κ of
Tables 1–2 with the env's defaults, "adaptation-off" (T1.1, θ ≡ 0) and "ekf"
(:class:`agents.estimators.EKFController` on the measurements).  Passive and true-state rows
run once per scenario with the default observer, whose estimate they ignore; the passive row
is still run under every observer, to measure its estimation error open loop.  The price of
estimation of a row fed an estimate is its metric divided by that of the same controller fed
the true state, same scenario and seed.  Writes ``benchmark.csv``, ``summary.md``,
``price_of_estimation.png`` and ``traces_<scenario>.png`` into ``--out``
(default ``results/benchmark``).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import multiprocessing as mp
import os
import shlex
import subprocess
import sys
import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from afo_gym import __version__
from afo_gym.commands import command_parser, load_sb3, positive_int
from afo_gym.commands.tune import BACKENDS, ray_session
from afo_gym.observer import KAPPAS
from agents.harness import (
    SCENARIOS,
    ControllerFactory,
    backstepping,
    episode_metrics,
    passive,
    rollout,
    with_ekf,
)

ENV_ID = "AFO-HalfCar-v0"
DEFAULT_OBSERVER = "T1.1"
OBSERVERS: dict[str, dict[str, Any]] = {
    **{k: {"kappa": k} for k in KAPPAS},
    "adaptation-off": {"kappa": DEFAULT_OBSERVER, "adaptation": False},
    "ekf": {"observe": "measurement"},
}
PRICE_METRICS = ("rms_heave_acc", "wk_rms_heave_acc", "rms_travel")
#: Env keyword arguments a saved policy keeps from its training run (they define its action).
MODEL_KEYS = ("control_period", "dt", "method", "max_force")
SMOKE = dict(scenarios=["bump", "iso_C_25"], observers=[DEFAULT_OBSERVER, "adaptation-off",
                                                          "ekf"], seeds=1, steps=200)
KEY_COLUMNS = ["controller", "feed", "observer", "scenario", "seed"]
METRIC_COLUMNS = [
    "length", "duration", "terminated", "diverged", "rms_heave_acc", "peak_heave_acc",
    "wk_rms_heave_acc", "rms_pitch_acc", "rms_travel", "max_travel", "dtl_front", "dtl_rear",
    "control_effort", "control_energy", "rms_estimation_error",
]
_LABELS = {"adaptation-off": "high-gain, θ ≡ 0", "ekf": "EKF, nominal model"}
_REFERENCE = ("passive", "backstepping-est")
_SUFFIX = {"estimate": "est", "true": "true", "measurement": "meas"}
_THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                "NUMBA_NUM_THREADS")


@dataclass(frozen=True)
class Job:
    """One (scenario, observer) cell: every controller that it concerns, all seeds."""

    scenario: str
    observer: str
    seeds: tuple[int, ...]
    steps: int | None
    models: tuple[str, ...]
    env_kwargs: tuple[tuple[str, Any], ...] = ()  # applied to every row, after the scenario


@dataclass(frozen=True)
class Entry:
    """A controller row of a job: its name, what it is fed and how it is built."""

    controller: str
    feed: str  # "none" (passive), "estimate", "true" or "measurement"
    factory: ControllerFactory
    env_kwargs: dict[str, Any]


_POLICIES: dict[str, Any] = {}


def _policy(model_dir: str) -> Any:
    """The saved policy of ``model_dir``, loaded once per process."""
    if model_dir not in _POLICIES:
        sb3 = load_sb3("benchmark")
        import torch

        torch.set_num_threads(1)
        _POLICIES[model_dir] = sb3.load_policy(model_dir)
    return _POLICIES[model_dir]


def _checked_policy(model_dir: str) -> Any:
    """:func:`_policy`, refused (ValueError) if it was trained on another env."""
    policy = _policy(model_dir)
    env_id = policy.settings.get("env", ENV_ID)
    if env_id != ENV_ID:
        raise ValueError(f"{model_dir} was trained on {env_id}, not {ENV_ID}")
    return policy


def _entries(job: Job) -> list[Entry]:
    default = job.observer == DEFAULT_OBSERVER
    entries = [Entry("passive", "none", passive, {}),
               Entry("backstepping-est", "estimate", backstepping, {})]
    if default:
        entries.append(Entry("backstepping-true", "true", backstepping, {}))
    for model_dir in job.models:
        policy = _checked_policy(model_dir)
        env_kwargs = policy.settings.get("env_kwargs", {})
        kw = {k: env_kwargs[k] for k in MODEL_KEYS if k in env_kwargs}
        name = f"sb3-{Path(model_dir).name}"
        feeds = (["measurement"] if default else []) if env_kwargs.get(
            "observe") == "measurement" else ["estimate"] + (["true"] if default else [])
        entries += [Entry(f"{name}-{_SUFFIX[feed]}", feed, lambda env, p=policy: p, kw)
                    for feed in feeds]
    return entries


def run_job(job: Job) -> tuple[list[dict[str, Any]], dict[tuple[str, str], np.ndarray]]:
    """Metrics rows of a job, and the seed-0 traces (t, z, ẑ, ż_uf, ẑ˙_uf) used in plots."""
    rows: list[dict[str, Any]] = []
    traces: dict[tuple[str, str], np.ndarray] = {}
    ekf = job.observer == "ekf"
    for e in _entries(job):
        fed_estimate = e.feed in ("none", "estimate")
        observer = job.observer if fed_estimate else DEFAULT_OBSERVER
        kw = {**SCENARIOS[job.scenario], **dict(job.env_kwargs), **e.env_kwargs,
              **(OBSERVERS[job.observer] if fed_estimate else {"observe": e.feed})}
        factory = with_ekf(e.factory) if ekf and fed_estimate else e.factory
        records = rollout(ENV_ID, kw, factory, job.seeds, max_episode_steps=job.steps)
        rows += [{"controller": e.controller, "feed": e.feed, "observer": observer,
                  "scenario": job.scenario, **episode_metrics(r)} for r in records]
        if fed_estimate and e.controller in ("passive", "backstepping-est") and \
                job.observer in (DEFAULT_OBSERVER, "ekf"):
            s = records[0].signals
            x, err = s["state"][:, [0, 5]], s["estimation_error"][:, [0, 5]]
            t = np.arange(1, len(x) + 1) * records[0].control_period
            traces[(e.controller, job.observer)] = np.column_stack([t, x[:, 0], x[:, 0]
                                                                    + err[:, 0], x[:, 1],
                                                                    x[:, 1] + err[:, 1]])
    return rows, traces


def _init_worker() -> None:
    import numba

    numba.set_num_threads(1)


@contextmanager
def _one_thread_per_process() -> Iterator[None]:
    """Children started inside see one thread for BLAS/OpenMP/numba; the parent is restored."""
    saved = {k: os.environ.get(k) for k in _THREAD_VARS}
    os.environ.update({k: "1" for k in _THREAD_VARS})
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k)
            else:
                os.environ[k] = v


def run_matrix(jobs: list[Job], workers: int, progress: bool = True, backend: str = "process",
               address: str | None = None
               ) -> tuple[list[dict[str, Any]], dict[str, dict[tuple[str, str], np.ndarray]]]:
    """Every job (``workers`` processes, or Ray tasks of one CPU each with ``backend="ray"``:
    a local Ray of ``workers`` CPUs, or the cluster at ``address``), rows in job order,
    traces per scenario."""
    results: list[Any] = [None] * len(jobs)
    bar = tqdm(total=len(jobs), desc="benchmark", unit="job", disable=not progress)
    if backend == "ray":
        with ray_session("benchmark", address, workers) as ray:
            task = ray.remote(num_cpus=1, runtime_env={
                "env_vars": dict.fromkeys(_THREAD_VARS, "1")})(_indexed)
            pending = [task.remote(item) for item in enumerate(jobs)]
            while pending:
                done, pending = ray.wait(pending)
                for i, res in ray.get(done):
                    results[i] = res
                    bar.update()
    elif workers > 1:
        with _one_thread_per_process():
            pool = mp.get_context("spawn").Pool(workers, initializer=_init_worker)
        with pool:
            for i, res in pool.imap_unordered(_indexed, list(enumerate(jobs))):
                results[i] = res
                bar.update()
    else:
        for i, job in enumerate(jobs):
            results[i] = run_job(job)
            bar.update()
    bar.close()
    rows = [r for job_rows, _ in results for r in job_rows]
    traces: dict[str, dict[tuple[str, str], np.ndarray]] = defaultdict(dict)
    for job, (_, tr) in zip(jobs, results, strict=True):
        traces[job.scenario].update(tr)
    return rows, traces


def _indexed(item: tuple[int, Job]) -> tuple[int, Any]:
    return item[0], run_job(item[1])


def add_price(rows: list[dict[str, Any]]) -> None:
    """``price_<metric>`` = metric(fed x̂) / metric(same controller fed x), in place; NaN
    unless both episodes ran to the end."""
    truth = {(r["controller"][:-len("-true")], r["scenario"], r["seed"]): r for r in rows
             if r["feed"] == "true" and not r["terminated"]}
    for r in rows:
        ref = truth.get((r["controller"][:-len("-est")], r["scenario"], r["seed"])) \
            if r["feed"] == "estimate" and not r["terminated"] else None
        for m in PRICE_METRICS:
            r[f"price_{m}"] = r[m] / ref[m] if ref is not None and ref[m] > 0 else math.nan


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    extra = [k for k in rows[0] if k not in KEY_COLUMNS + METRIC_COLUMNS]
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, KEY_COLUMNS + METRIC_COLUMNS + extra)
        w.writeheader()
        w.writerows(rows)


def _mean(rows: list[dict[str, Any]], key: str) -> float:
    v = [r[key] for r in rows if not r["terminated"] and np.isfinite(r[key])]
    return float(np.mean(v)) if v else math.nan


def _fmt(v: float) -> str:
    if not np.isfinite(v):
        return "—"
    return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.3e}"


def _table(header: list[str], body: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header),
            *("| " + " | ".join(row) + " |" for row in body), ""]


def unstable_cells(rows: list[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    """(observer, scenario) → its terminated passive and backstepping-est episodes: the
    reference loops that decide whether an observer variant is stable on a scenario."""
    cells: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if r["terminated"] and r["controller"] in _REFERENCE:
            cells[(r["observer"], r["scenario"])].append(r)
    return cells


def _revision() -> str:
    """The package version, and ``git describe --always --dirty`` when it runs from a
    checkout (an editable install)."""
    root = Path(__file__).resolve().parents[2]
    try:
        if not (root / ".git").exists():
            raise OSError
        return __version__ + ", git " + subprocess.run(
            ["git", "describe", "--always", "--dirty"], capture_output=True, text=True,
            check=True, cwd=root).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return __version__


def _best(by: dict[tuple[str, str, str], list[dict[str, Any]]], controller: str,
          scenario: str) -> str | None:
    """The κ variant with the lowest mean rms_heave_acc for ``controller`` on ``scenario``."""
    scores = {o: _mean(rs, "rms_heave_acc") for (c, o, s), rs in by.items()
              if c == controller and s == scenario and o in KAPPAS
              and not any(r["terminated"] for r in rs)}
    return min(scores, key=scores.get) if scores else None


def _mean_std(rows: list[dict[str, Any]], key: str) -> str:
    """Mean ± std over the episodes that ran to the end, and how many did not."""
    v = [r[key] for r in rows if not r["terminated"]]
    ended = f"{len(rows) - len(v)}/{len(rows)} terminated"
    if not v:
        return ended
    std = float(np.std(v)) if np.ptp(v) > 1e-12 * abs(np.mean(v)) else 0.0
    text = _fmt(float(np.mean(v))) + (f" ± {std:.2g}" if len(v) > 1 else "")
    return text + (f" ({ended})" if len(v) < len(rows) else "")


def summarize(rows: list[dict[str, Any]], command: str, wall: float, workers: int) -> str:
    """The markdown summary: per-scenario controllers, per-observer price, unstable cells."""
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    observers = list(dict.fromkeys(r["observer"] for r in rows if r["feed"] != "true"))
    seeds = sorted({r["seed"] for r in rows})
    by: dict[tuple[str, str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by[(r["controller"], r["observer"], r["scenario"])].append(r)
    unstable = unstable_cells(rows)
    out = ["# Benchmark summary", "", f"`{command}` — revision {_revision()}, {len(rows)} "
           f"episodes, seeds {seeds}, {workers} worker(s), {wall:.0f} s wall.", "",
           "Means (± std over seeds) of the episodes that ran to the end (terminated ones are "
           "listed at the bottom).  price = metric(fed x̂) / metric(same controller fed x).", ""]
    cols = ["wk_rms_heave_acc", "peak_heave_acc", "rms_pitch_acc", "rms_travel", "max_travel",
            "dtl_front", "dtl_rear", "control_energy", "rms_estimation_error",
            "price_rms_heave_acc"]
    shown = (DEFAULT_OBSERVER, "adaptation-off", "ekf")
    for s in scenarios:
        out += [f"## Scenario `{s}`", ""]
        body = []
        for c, o, sc in by:
            best = _best(by, c, s) if c.endswith("-est") else None
            if sc != s or (c == "passive" and o != DEFAULT_OBSERVER) or (
                    c.endswith("-est") and o not in shown and o != best):
                continue
            body.append([c, o + (" (best κ)" if o == best else ""),
                         _mean_std(by[(c, o, s)], "rms_heave_acc"),
                         *(_fmt(_mean(by[(c, o, s)], m)) for m in cols)])
        out += _table(["controller", "observer", "rms_heave_acc", *cols], body)
    out += ["## Observers (backstepping fed the observer's estimate)", "",
            "est. error open loop: under the passive controller, mean over the episodes "
            "that ran to the end; closed loop (under backstepping-est) and price: means over "
            "the scenarios on which the observer is stable (no episode terminated).", ""]
    body = []
    for o in observers:
        stable = [s for s in scenarios if (o, s) not in unstable]
        pas = [r for s in scenarios for r in by[("passive", o, s)]]
        est = [r for s in stable for r in by[("backstepping-est", o, s)]]
        body.append([o, KAPPAS[o].alias if o in KAPPAS else _LABELS[o],
                     f"{len(stable)}/{len(scenarios)}",
                     _fmt(_mean(pas, "rms_estimation_error")),
                     _fmt(_mean(est, "rms_estimation_error")),
                     *(_fmt(_mean(est, f"price_{m}")) for m in PRICE_METRICS)])
    out += _table(["observer", "κ", "stable scenarios", "est. error open loop",
                   "est. error closed loop", *(f"price {m}" for m in PRICE_METRICS)], body)
    out += ["### Price of estimation (rms_heave_acc) per observer and scenario", ""]
    body = [[o, *("unstable" if (o, s) in unstable else
                  _fmt(_mean(by[("backstepping-est", o, s)], "price_rms_heave_acc"))
                  for s in scenarios)] for o in observers]
    out += _table(["observer", *scenarios], body)
    if all(o in observers for o in shown):
        out += _adaptation_table(by, scenarios)
    others: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        if r["controller"] not in _REFERENCE:
            others[(r["controller"], r["scenario"])].append(r)
    body = [[c, s, f"{len(ended)}/{len(rs)}", str(len({r['observer'] for r in ended})),
             _fmt(min(r["duration"] for r in ended))]
            for (c, s), rs in others.items() if (ended := [r for r in rs if r["terminated"]])]
    if body:
        out += ["## Terminated episodes of the other controllers", ""]
        out += _table(["controller", "scenario", "terminated (all observers)",
                       "observers affected", "earliest end (s)"], body)
    out += ["## Unstable variants", "",
            "Cells (observer, scenario) where an episode of passive or backstepping-est "
            "terminated: left the envelope, or the observer diverged.", ""]
    body = []
    for (o, s), rs in sorted(unstable.items(), key=lambda kv: (observers.index(kv[0][0]),
                                                               scenarios.index(kv[0][1]))):
        ended = ", ".join(f"{c} {sum(r['controller'] == c for r in rs)}/{len(by[(c, o, s)])}"
                          for c in dict.fromkeys(r["controller"] for r in rs))
        body.append([o, s, ended, "yes" if any(r["diverged"] for r in rs) else "no",
                     _fmt(min(r["duration"] for r in rs))])
    out += _table(["observer", "scenario", "terminated episodes", "observer diverged",
                   "earliest end (s)"], body) if body else ["None.", ""]
    return "\n".join(out)


def _adaptation_table(by: dict[tuple[str, str, str], list[dict[str, Any]]],
                      scenarios: list[str]) -> list[str]:
    """Adaptive T1.1 vs adaptation off vs the EKF, 4 digits, paired relative differences."""
    def m(c: str, o: str, s: str, key: str) -> float:
        return _mean(by[(c, o, s)], key)

    body = []
    for s in scenarios:
        err = [m("passive", o, s, "rms_estimation_error")
               for o in (DEFAULT_OBSERVER, "adaptation-off", "ekf")]
        acc = [m("backstepping-est", o, s, "rms_heave_acc")
               for o in (DEFAULT_OBSERVER, "adaptation-off", "ekf")]
        body.append([s, *(f"{v:.4g}" for v in err[:2]), f"{100 * (err[0] / err[1] - 1):+.2f}",
                     f"{err[2]:.4g}", *(f"{v:.4g}" for v in acc[:2]),
                     f"{100 * (acc[0] / acc[1] - 1):+.2f}", f"{acc[2]:.4g}",
                     f"{m('backstepping-true', DEFAULT_OBSERVER, s, 'rms_heave_acc'):.4g}"])
    return ["### Adaptation on vs off vs EKF", "",
            f"Estimation error open loop (passive) and rms_heave_acc of backstepping fed the "
            f"estimate; Δ % = {DEFAULT_OBSERVER} (adaptive) relative to adaptation-off.", "",
            *_table(["scenario", f"est. err {DEFAULT_OBSERVER}", "est. err off", "Δ %",
                     "est. err EKF", f"acc {DEFAULT_OBSERVER}", "acc off", "Δ %", "acc EKF",
                     "acc true state"], body)]


def plot_price(rows: list[dict[str, Any]], path: Path) -> None:
    """Bar chart: mean price (rms_heave_acc) of backstepping per observer, with the range of
    its per-scenario means; unstable observers marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    observers = list(dict.fromkeys(r["observer"] for r in rows if r["feed"] == "estimate"))
    cells = unstable_cells(rows)
    unstable = {o for o, _ in cells}
    stable = [r for r in rows if r["controller"] == "backstepping-est"
              and (r["observer"], r["scenario"]) not in cells]
    means, lo, hi = [], [], []
    for o in observers:
        mine = [r for r in stable if r["observer"] == o]
        per = [_mean([r for r in mine if r["scenario"] == s], "price_rms_heave_acc")
               for s in dict.fromkeys(r["scenario"] for r in mine)] or [math.nan]
        means.append(_mean(mine, "price_rms_heave_acc"))
        lo.append(min(per))
        hi.append(max(per))
    m = np.nan_to_num(means)
    fig, ax = plt.subplots(figsize=(9, 4.2))
    ax.bar(range(len(observers)), m, color=["tab:red" if o in unstable else "tab:blue"
                                            for o in observers])
    ax.errorbar(range(len(observers)), m, yerr=[m - np.nan_to_num(lo), np.nan_to_num(hi) - m],
                fmt="none", ecolor="k", capsize=3, lw=0.8)
    for i, (o, v) in enumerate(zip(observers, means, strict=True)):
        label = "unstable" if not np.isfinite(v) else f"{v:.2f}" + ("*" * (o in unstable))
        ax.text(i, 0.05, label, ha="center", va="bottom", fontsize=7, rotation=90,
                color="k" if not np.isfinite(v) else "w")
    ax.axhline(1.0, color="k", lw=0.8, ls="--")
    ax.set_ylim(0, 1.1 * max(np.nanmax(np.nan_to_num(hi)), 1.0))
    ax.set_xticks(range(len(observers)), observers, rotation=45, ha="right")
    ax.set_ylabel("price of estimation\nRMS heave acc. (fed x̂) / (fed x)")
    ax.set_title("Law (46) fed each observer's estimate: mean over scenarios and seeds, bars = "
                 "range of the scenario means\nred, *: unstable on some scenario (mean over "
                 "the others)", fontsize=9)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_traces(traces: dict[tuple[str, str], np.ndarray], scenario: str, path: Path) -> None:
    """Heave and front-wheel velocity: truth vs the default observer's and the EKF's estimate."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    for row, controller in enumerate(("passive", "backstepping-est")):
        for col, (label, unit) in enumerate((("heave z", "m"), ("front-wheel velocity", "m/s"))):
            ax = axes[row, col]
            for observer, color in ((DEFAULT_OBSERVER, "tab:blue"), ("ekf", "tab:orange")):
                tr = traces.get((controller, observer))
                if tr is None:
                    continue
                ax.plot(tr[:, 0], tr[:, 1 + 2 * col], color=color, lw=1.0, alpha=0.6,
                        label=f"truth ({observer} run)")
                ax.plot(tr[:, 0], tr[:, 2 + 2 * col], color=color, lw=1.0, ls="--",
                        label=f"estimate {observer}")
            ax.set_title(f"{controller}: {label}", fontsize=9)
            ax.set_ylabel(unit)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(f"Scenario {scenario}, seed 0: adaptive fuzzy observer {DEFAULT_OBSERVER} "
                 "vs EKF", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _choices(value: str, valid: list[str], what: str) -> list[str]:
    names = [v for v in value.split(",") if v]
    if not names:
        raise argparse.ArgumentTypeError(f"give at least one {what}; valid: {valid}")
    bad = [v for v in names if v not in valid]
    if bad:
        raise argparse.ArgumentTypeError(f"unknown {what} {bad}; valid: {valid}")
    return names


def parser() -> argparse.ArgumentParser:
    p = command_parser(__name__, __doc__)
    p.add_argument("--seeds", type=int, default=3, help="episodes per cell: seeds 0..N-1")
    p.add_argument("--smoke", action="store_true",
                   help=f"tiny subset for CI: {SMOKE['scenarios']}, {SMOKE['observers']}, "
                        f"1 seed, {SMOKE['steps']} steps (overrides the options below)")
    p.add_argument("--scenarios", type=lambda v: _choices(v, list(SCENARIOS), "scenario"),
                   default=list(SCENARIOS),
                   help=f"comma-separated subset of {', '.join(SCENARIOS)} (default: all)")
    p.add_argument("--observers", type=lambda v: _choices(v, list(OBSERVERS), "observer"),
                   default=list(OBSERVERS),
                   help=f"comma-separated subset of {', '.join(OBSERVERS)} (default: all; "
                        f"{DEFAULT_OBSERVER} always runs: the true-state rows need it)")
    p.add_argument("--models", type=lambda v: [m for m in v.split(",") if m], default=[],
                   help="comma-separated SB3 model folders (written by afo-gym train)")
    p.add_argument("--max-episode-steps", type=positive_int, default=None,
                   help="cut every episode after this many steps (default: the env's length)")
    p.add_argument("--env-kwargs", type=json.loads, default={},
                   help="JSON dict of env keyword arguments for every row (e.g. a finer dt)")
    p.add_argument("--workers", type=int, default=2,
                   help="processes that run the (scenario, observer) cells (with --backend "
                        "ray: the CPUs of the local Ray)")
    p.add_argument("--backend", choices=BACKENDS, default="process",
                   help="what runs the cells: a process pool, or Ray tasks (needs the tune "
                        "extra, pip install \"afo-gym[tune]\"); the rows are the same")
    p.add_argument("--address", default=None,
                   help="with --backend ray: join the Ray cluster at this address ('auto', "
                        "'ray://host:10001') instead of starting one on this machine")
    return p


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = parser()
    args = p.parse_args(argv)
    if args.smoke:
        args.scenarios, args.observers = SMOKE["scenarios"], SMOKE["observers"]
        args.seeds, args.max_episode_steps = SMOKE["seeds"], SMOKE["steps"]
    if args.seeds < 1 or args.workers < 1:
        p.error("--seeds and --workers must be >= 1")
    if args.address and args.backend != "ray":
        p.error("--address needs --backend ray")
    if not isinstance(args.env_kwargs, dict):
        p.error("--env-kwargs must be a JSON object")
    try:  # the env's own checks of its settings, before anything is written
        gym.make(ENV_ID, **args.env_kwargs).close()
    except (gym.error.Error, TypeError, ValueError) as e:
        p.error(f"--env-kwargs {json.dumps(args.env_kwargs)}: {e}")
    for model_dir in args.models:  # loaded (once per process): a bad one fails before --out
        try:
            _checked_policy(str(Path(model_dir)))
        except (OSError, ValueError) as e:
            p.error(f"--models {model_dir}: {e}")
    if DEFAULT_OBSERVER not in args.observers:  # the true-state reference runs with it
        args.observers = [DEFAULT_OBSERVER, *args.observers]
    return args


def main(argv: list[str] | None = None) -> Path:
    args = parse_args(argv)
    command = "afo-gym benchmark " + shlex.join(sys.argv[1:] if argv is None else argv)
    args.out.mkdir(parents=True, exist_ok=True)
    seeds = tuple(range(args.seeds))
    models = tuple(str(Path(m)) for m in args.models)
    env_kwargs = tuple(sorted(args.env_kwargs.items()))
    jobs = [Job(s, o, seeds, args.max_episode_steps, models, env_kwargs)
            for s in args.scenarios for o in args.observers]
    start = time.perf_counter()
    rows, traces = run_matrix(jobs, args.workers, not args.no_progress, args.backend,
                              args.address)
    wall = time.perf_counter() - start
    add_price(rows)
    write_csv(rows, args.out / "benchmark.csv")
    (args.out / "summary.md").write_text(summarize(rows, command, wall, args.workers))
    plot_price(rows, args.out / "price_of_estimation.png")
    for scenario, tr in traces.items():
        plot_traces(tr, scenario, args.out / f"traces_{scenario}.png")
    print(f"{len(rows)} episodes in {wall:.0f} s -> {args.out / 'benchmark.csv'}, "
          f"{args.out / 'summary.md'}")
    return args.out
