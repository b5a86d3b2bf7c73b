"""Tune the adaptive fuzzy observer's design on Ray Tune with Optuna's TPE sampler.

    afo-gym tune --problem example1 --trials 500 --no-universes --out results/tune/example1_final
    afo-gym tune --problem half-car --trials 150 --out results/tune/half_car_final
    afo-gym tune --smoke --out /tmp/tune        # 3 tiny trials: seconds, plus ray.init
    afo-gym tune --address auto ...             # join a running Ray cluster

Needs the ``tune`` extra: ``pip install "afo-gym[tune]"`` (Ray Tune and Optuna).  Without
``--address`` the command starts Ray on this machine (``--cpus`` CPUs) and stops it at the
end.  Each trial is one design: the corrective term κ (Tables 1–2, ``--kappas``), k, its
constants μ, k_o, ε₀, p where κ has them, the PI law's c₁, c₂, σ (eq. 40) and scale
factors of the membership universes (unless ``--no-universes``): one per input x̂1, x̂2, u
of observer (42) (``membership_scale``), one for the positions and one for the velocities
of observer (47) (``ranges``).  Its objective is the RMS estimation error of ``--states``
(divided by the task's error scales; Example 1: 1 m, 1 m/s) or, for the half-car, the
price of estimation (``price``, the default), the mean over the training scenarios:

* ``example1``: :func:`afo_gym.paper.simulate_example1` (IMEX at dt = 1e-3 s; the design
  keeps that step), errors on t ∈ [5, 20] s; trained on the paper's square wave (1 N, 2 s)
  and a square wave of 1.5 N, 4 s with measurement noise (std 1e-3 m, drawn at 1 kHz:
  noise is what bounds k; the larger swing is what keeps the fuzzy model general).
* ``half-car``: AFO-HalfCar-v0 under law (46) fed x̂ (the benchmark's backstepping-est),
  one episode per seed batched in one vector env; price = its RMS heave acceleration over
  that of law (46) fed x, per episode; trained on the bump, the bump with noise and ISO
  8608 class C at 10 and 25 m/s (seeds 0, 1).

The winner is then run on held-out scenarios it never saw (other inputs, amplitudes and
noise for Example 1; other roads, speeds, masses, noise and seeds for the half-car), with
adaptation off (the ablation) and against the paper's design; for the half-car also the
price of estimation of law (46) against the EKF's.  Writes into ``--out``: ``trials.csv``
(every trial), ``design.json`` (the winner's keyword arguments: ``simulate_example1(**d)``,
``simulate_example2(..., **d)``, ``gym.make(env, **d)``), ``best.json`` (its metrics),
``report.md`` and ``search.png``; Ray's own files under ``ray/``.  The two commands above
found :data:`afo_gym.paper.TUNED_EXAMPLE1` and ``TUNED_HALF_CAR`` (docs/tuning.md).
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import math
import os
import shlex
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from tqdm import tqdm

from afo_gym.commands import command_parser, seed
from afo_gym.observer import KAPPAS, kappa_id
from afo_gym.paper import simulate_example1
from afo_gym.plants import half_car, mass_spring_damper

ENV_ID = "AFO-HalfCar-v0"
#: Example 1's window (s) and the step the tuner simulates it with (IMEX: every κ is stable).
EX1_T0, EX1_DT, EX1_METHOD = 5.0, 1e-3, "imex"
#: Sweep backends of afo-gym benchmark and train: a process pool (the default), or Ray.
BACKENDS = ("process", "ray")
#: Random trials before TPE models the good and the bad ones (at most a fifth of --trials).
STARTUP = 60
#: Control steps of a half-car episode with --smoke (1 s: the paper's front bump is at 0.5 s).
SMOKE_STEPS = 200
#: Objective of a run that failed (observer diverged, episode terminated, not finite).
FAILED = 1e3
#: States of observer (47) whose universes each scale factor stretches.
HALF_CAR_GROUPS = {"scale_position": (0, 2, 4, 6), "scale_velocity": (1, 3, 5, 7)}
#: Scale factors of observer (42)'s memberships on η̂ = [x̂1, x̂2, u] (membership_scale).
EXAMPLE1_SCALES = ("scale_x1", "scale_x2", "scale_u")
#: Search ranges (log-uniform): (low, high).
SPACE = {"mu": (1e-3, 1e2), "k_o": (1.0, 1e4), "eps0": (1e-4, 1.0), "p": (0.1, 1.0),
         "c1": (1e-1, 1e7), "c2": (1e-3, 1e3), "sigma": (1e-9, 1.0), "scale": (0.25, 4.0)}
_TERM_PARAMS = {"none": (), "sign": ("mu",), "sat": ("mu",), "tanh": ("mu", "k_o"),
                "sinh": ("mu", "k_o"), "arctan": ("mu", "k_o"), "fraction": ("mu", "eps0"),
                "power": ("mu", "p")}


@dataclass(frozen=True)
class Scenario:
    """A run the objective averages over: simulate_example1 keywords, or half-car env keywords
    (``seeds``: one episode each, batched)."""

    name: str
    kwargs: dict[str, Any]
    seeds: tuple[int, ...] = (0,)


@dataclass(frozen=True)
class Problem:
    """What a design is tuned on: its states, scales, scenarios, k range and evaluation."""

    name: str
    states: tuple[str, ...]
    scales: tuple[float, ...]
    default_states: tuple[str, ...]
    train: tuple[Scenario, ...]
    held_out: tuple[Scenario, ...]
    k_range: tuple[float, float]
    known: tuple[dict[str, Any], ...]  # designs tried first, as search parameters
    run: Callable[[dict[str, Any], Scenario, bool], list[np.ndarray | None]]
    scale_names: tuple[str, ...]  # scale factors of the membership universes
    universes: Callable[[list[float]], dict[str, Any]]  # factors -> design keywords
    step: tuple[tuple[str, Any], ...] = ()  # simulation keywords every design keeps

    def design(self, params: dict[str, Any]) -> dict[str, Any]:
        """The keyword arguments of a design from its search parameters."""
        design = {k: v for k, v in params.items() if k not in self.scale_names}
        design.update(self.step)
        if any(name in params for name in self.scale_names):
            design.update(self.universes([params[name] for name in self.scale_names]))
        return design

    def score(self, errors: list[np.ndarray | None], states: tuple[str, ...]) -> float:
        """sqrt(mean over ``states`` of (RMS error / scale)²), the mean over ``errors`` (one
        vector of per-state RMS errors per run; None: the run failed)."""
        idx = [self.states.index(s) for s in states]
        scale = np.asarray(self.scales)[idx]
        vals = [float(np.sqrt(np.mean((e[idx] / scale) ** 2))) if e is not None else FAILED
                for e in errors]
        vals = [v if math.isfinite(v) else FAILED for v in vals]
        return float(np.mean(vals))


def _run_example1(design: dict[str, Any], scenario: Scenario, smoke: bool
                  ) -> list[np.ndarray | None]:
    """Per-state RMS errors of Example 1 on t ≥ 5 s (None if the observer diverged)."""
    kw = {**scenario.kwargs, **({"t_final": EX1_T0 + 0.5} if smoke else {})}
    res = simulate_example1(**design, **kw)
    err = res.error[res.t >= EX1_T0]
    return [np.sqrt(np.mean(err**2, axis=0)) if res.status == 0 else None]


def _run_half_car(design: dict[str, Any], scenario: Scenario, smoke: bool
                  ) -> list[np.ndarray | None]:
    """Per episode of law (46) fed x̂: the RMS estimation error of each state and the price of
    estimation, RMS heave acceleration over that of law (46) fed x (None if it terminated)."""
    fed_x = _fed_true_heave(scenario, smoke)
    return [np.array([*(m[f"est_err_{s}"] for s in half_car.STATE_NAMES),
                      m["rms_heave_acc"] / ref if ref > 0 else math.inf])
            if not m["terminated"] else None
            for m, ref in zip(_episodes(design, scenario, smoke), fed_x, strict=True)]


_FED_TRUE: dict[tuple[str, tuple[int, ...], bool], list[float]] = {}


def _fed_true_heave(scenario: Scenario, smoke: bool) -> list[float]:
    """RMS heave acceleration of law (46) fed x per episode of ``scenario`` (once a process)."""
    key = (scenario.name, scenario.seeds, smoke)
    if key not in _FED_TRUE:
        _FED_TRUE[key] = [m["rms_heave_acc"] for m in _episodes({}, scenario, smoke, "true")]
    return _FED_TRUE[key]


def _episodes(design: dict[str, Any], scenario: Scenario, smoke: bool,
              feed: str = "estimate") -> list[dict[str, Any]]:
    """Episode metrics of law (46) fed x̂ ("estimate"), x ("true") or an EKF ("ekf")."""
    from agents.harness import backstepping, episode_metrics, rollout, with_ekf

    kw = {**scenario.kwargs, **design} if feed == "estimate" else {
        **scenario.kwargs, "observe": "true" if feed == "true" else "measurement"}
    factory = with_ekf(backstepping) if feed == "ekf" else backstepping
    seeds = scenario.seeds[:1] if smoke else scenario.seeds
    records = rollout(ENV_ID, kw, factory, seeds, max_episode_steps=SMOKE_STEPS if smoke else None)
    return [episode_metrics(r) for r in records]


def _example1_scales(factors: list[float]) -> dict[str, Any]:
    """``membership_scale`` of observer (42) (:func:`afo_gym.paper.example1_grid`)."""
    return {"membership_scale": list(factors)}


def _half_car_ranges(factors: list[float]) -> dict[str, Any]:
    """``ranges`` of observer (47) with each group of HALF_CAR_GROUPS stretched."""
    ranges = [list(r) for r in half_car.OBSERVER_RANGES]
    for factor, states in zip(factors, HALF_CAR_GROUPS.values(), strict=True):
        for i in states:
            ranges[i] = [factor * v for v in ranges[i]]
    return {"ranges": ranges}


def _half_car_scenarios() -> tuple[tuple[Scenario, ...], tuple[Scenario, ...]]:
    from agents.harness import SCENARIOS

    train = ("bump", "bump_noise", "iso_C_10", "iso_C_25")
    held = {**{k: v for k, v in SCENARIOS.items() if k not in train},
            "iso_C_15_noise": {**SCENARIOS["iso_C_10"], "speed": 15.0, "noise_std": 1e-3}}
    return (tuple(Scenario(s, SCENARIOS[s], (0, 1)) for s in train),
            tuple(Scenario(s, kw, (100, 101, 102)) for s, kw in held.items()))


def _problems() -> dict[str, Problem]:
    square = {"input": "square", "amplitude": 1.0, "period": 2.0}
    ex1 = Problem(
        name="example1", states=mass_spring_damper.SPEC.state_names, scales=(1.0, 1.0),
        default_states=("x2",),
        train=(Scenario("paper", square),
               Scenario("square_1.5_4s_noise_1e-3", {**square, "amplitude": 1.5, "period": 4.0,
                                                     "noise_std": 1e-3, "seed": 0})),
        held_out=(Scenario("sine", {"input": "sine", "amplitude": 1.0, "period": 3.0}),
                  Scenario("sine_noise_1e-3", {"input": "sine", "amplitude": 0.8,
                                               "period": 2.5, "noise_std": 1e-3, "seed": 2}),
                  Scenario("square_0.5", {**square, "amplitude": 0.5}),
                  Scenario("square_1.25_3s", {**square, "amplitude": 1.25, "period": 3.0}),
                  Scenario("square_1.5_4s", {**square, "amplitude": 1.5, "period": 4.0}),
                  Scenario("noise_1e-3", {**square, "noise_std": 1e-3, "seed": 1})),
        k_range=(1.5, 100.0),
        known=({"kappa": "T1.5", "k": 2.0, "mu": mass_spring_damper.OBSERVER_MU, "k_o": 1000.0,
                "c1": 8.0, "c2": 120.0, "sigma": 0.3, **dict.fromkeys(EXAMPLE1_SCALES, 1.0)},
               {"kappa": "T1.1", "k": 10.0, "c1": 1e4, "c2": 120.0, "sigma": 1e-3,
                **dict.fromkeys(EXAMPLE1_SCALES, 1.0)}),
        run=_run_example1, scale_names=EXAMPLE1_SCALES,
        universes=_example1_scales,
        step=(("dt", EX1_DT), ("method", EX1_METHOD)))
    train, held = _half_car_scenarios()
    car = Problem(
        name="half-car", states=(*half_car.STATE_NAMES, "price"),
        scales=(0.01, 0.1, 0.01, 0.1, 0.01, 0.25, 0.01, 0.25, 1.0),
        default_states=("price",), train=train, held_out=held, k_range=(2.0, 1000.0),
        known=tuple({"kappa": "T1.1", "k": k, "c1": 50.0, "c2": 50.0, "sigma": 0.1,
                     "scale_position": 1.0, "scale_velocity": 1.0} for k in (15.0, 30.0)),
        run=_run_half_car, scale_names=tuple(HALF_CAR_GROUPS), universes=_half_car_ranges)
    return {p.name: p for p in (ex1, car)}


def objective(problem: Problem, design: dict[str, Any], scenarios: tuple[Scenario, ...],
              states: tuple[str, ...], smoke: bool = False) -> tuple[float, dict[str, float]]:
    """(mean objective over ``scenarios``, each scenario's) of ``design``."""
    each = {s.name: problem.score(problem.run(design, s, smoke), states) for s in scenarios}
    return float(np.mean(list(each.values()))), each


def suggest(trial: Any, problem: Problem, kappas: tuple[str, ...], universes: bool = True
            ) -> None:
    """The search space, define-by-run (Optuna): κ, then the constants κ has, k, c₁, c₂, σ and
    (``universes``) the membership universes' scale factors."""
    kappa = trial.suggest_categorical("kappa", kappas)
    v = KAPPAS[kappa]
    names = [n for n in _TERM_PARAMS[v.term] if not (n == "p" and v.exponent is not None)]
    trial.suggest_float("k", *problem.k_range, log=True)
    for name in (*names, "c1", "c2", "sigma"):
        trial.suggest_float(name, *SPACE[name], log=True)
    for name in problem.scale_names if universes else ():
        trial.suggest_float(name, *SPACE["scale"], log=True)


def _trial(config: dict[str, Any], context: dict[str, Any]) -> None:
    """One Ray Tune trial: the design's objective on the training scenarios."""
    import numba
    from ray import tune

    numba.set_num_threads(1)
    problem = _problems()[context["problem"]]
    start = time.perf_counter()
    value, each = objective(problem, problem.design(config), problem.train,
                            context["states"], context["smoke"])
    tune.report({"objective": value, **{f"train_{k}": v for k, v in each.items()},
                 "trial_wall_s": time.perf_counter() - start})


def load_ray(command: str, *extra: str) -> ModuleType:
    """:mod:`ray` (and the modules ``extra``), imported on first need; without the ``tune``
    extra, exits with the install command for ``afo-gym <command>``."""
    try:
        import importlib

        import ray

        for name in extra:
            importlib.import_module(name)
    except ImportError as e:
        raise SystemExit(f"afo-gym {command} needs Ray Tune and Optuna ({e}); install them "
                         'with: pip install "afo-gym[tune]"') from e
    return ray


@contextmanager
def ray_session(command: str, address: str | None, cpus: int) -> Iterator[ModuleType]:
    """Ray, started on this machine with ``cpus`` CPUs (``address`` None) or joined at
    ``address``; left running if it already was (a caller's own ``ray.init``)."""
    ray = load_ray(command)
    if ray.is_initialized():
        yield ray
        return
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    ray.init(address=address, num_cpus=None if address else cpus, include_dashboard=False,
             log_to_driver=False, logging_level="warning")
    try:
        yield ray
    finally:
        ray.shutdown()


def run_search(problem: Problem, args: argparse.Namespace) -> list[dict[str, Any]]:
    """Every trial of the search (config, objective, per-scenario objective, wall time)."""
    import optuna
    from ray import tune
    from ray.tune.logger import JsonLoggerCallback
    from ray.tune.search.optuna import OptunaSearch

    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(
        seed=args.seed, n_startup_trials=min(STARTUP, max(1, args.trials // 5)), multivariate=True,
        group=True, constant_liar=True)
    first = [{k: v for k, v in d.items() if args.universes or k not in problem.scale_names}
             for d in problem.known if d["kappa"] in args.kappas] or None
    search = OptunaSearch(functools.partial(suggest, problem=problem, kappas=args.kappas,
                                            universes=args.universes),
                          metric="objective", mode="min", sampler=sampler,
                          points_to_evaluate=first)
    bar = tqdm(total=args.trials, desc=f"tune {problem.name}", unit="trial",
               disable=args.no_progress)
    rows: list[dict[str, Any]] = []

    class Progress(tune.Callback):
        """Keeps each trial's row (in the order they finish) and moves the bar, which shows the
        best objective so far."""

        def on_trial_result(self, iteration: int, trials: list, trial: Any, result: dict,
                            **info: Any) -> None:
            rows.append({"trial": len(rows), "trial_id": trial.trial_id, **trial.config,
                         **{k: v for k, v in result.items()
                            if k in ("objective", "trial_wall_s") or k.startswith("train_")}})
            bar.update()
            bar.set_postfix(best=f"{min(r['objective'] for r in rows):.4g}")

    # Ray's quiet console (verbose=0 of the classic reporter) and per-trial JSON results only.
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")
    os.environ.setdefault("TUNE_DISABLE_AUTO_CALLBACK_LOGGERS", "1")
    context = {"problem": problem.name, "states": args.states, "smoke": args.smoke}
    trainable = tune.with_resources(tune.with_parameters(_trial, context=context), {"cpu": 1})
    tuner = tune.Tuner(
        trainable,
        tune_config=tune.TuneConfig(search_alg=search, num_samples=args.trials,
                                    max_concurrent_trials=args.concurrency, reuse_actors=True),
        run_config=tune.RunConfig(name=problem.name, storage_path=str(args.storage.resolve()),
                                  verbose=0, callbacks=[Progress(), JsonLoggerCallback()]))
    failed = len(tuner.fit().errors)
    bar.close()
    if failed:
        print(f"afo-gym tune: {failed} trial(s) raised; their logs are under {args.storage}",
              file=sys.stderr)
    if not rows:
        raise SystemExit(f"afo-gym tune: no trial finished (see the Ray logs under "
                         f"{args.storage})")
    return rows


def evaluate_design(problem: Problem, design: dict[str, Any], states: tuple[str, ...],
                    smoke: bool) -> dict[str, Any]:
    """The design, its ablation (adaptation off) and the paper's design on the training and
    held-out scenarios; the half-car also with law (46) fed x and fed an EKF."""
    scenarios = problem.train + problem.held_out
    out: dict[str, Any] = {}
    for label, d in (("tuned", design), ("adaptation_off", {**design, "adaptation": False}),
                     ("paper", {})):  # the paper's: the defaults, as reproduced
        out[label] = objective(problem, d, scenarios, states, smoke)[1]
    if problem.name == "half-car":
        acc = {feed: {s.name: float(np.mean([m["rms_heave_acc"] for m in
                                             _episodes(design, s, smoke, feed)]))
                      for s in scenarios} for feed in ("estimate", "true", "ekf")}
        out["rms_heave_acc"] = acc
        out["price"] = {feed: {s: acc[feed][s] / acc["true"][s] for s in acc["true"]}
                        for feed in ("estimate", "ekf")}
    return out


def write_trials(rows: list[dict[str, Any]], path: Path) -> None:
    keys = ["trial", "trial_id", "objective", "kappa", "k", *SPACE.keys()]
    cols = [k for k in keys if any(k in r for r in rows)]
    cols += [k for k in dict.fromkeys(k for r in rows for k in r) if k not in cols]
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, cols)
        w.writeheader()
        w.writerows(rows)


def plot_search(rows: list[dict[str, Any]], problem: Problem, path: Path) -> None:
    """Objective per trial (by κ) with the running best, and against k."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    obj = np.array([r["objective"] for r in rows])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    kappas = list(dict.fromkeys(r["kappa"] for r in rows))
    colors = plt.get_cmap("tab20")(np.linspace(0, 1, max(len(kappas), 2)))
    for kap, c in zip(kappas, colors, strict=False):
        sel = [i for i, r in enumerate(rows) if r["kappa"] == kap]
        ax1.scatter(sel, obj[sel], s=12, color=c, label=kap)
        ax2.scatter([rows[i]["k"] for i in sel], obj[sel], s=12, color=c)
    ax1.plot(np.minimum.accumulate(obj), "k-", lw=1.2, label="best so far")
    for ax in (ax1, ax2):
        ax.set_yscale("log")
        ax.set_ylim(top=min(obj.max(), FAILED) * 1.5)
        ax.grid(alpha=0.3, which="both")
        ax.set_ylabel("objective (mean over training scenarios)")
    ax1.set_xlabel("trial")
    ax2.set_xlabel("k")
    ax2.set_xscale("log")
    ax1.legend(fontsize=6, ncol=3)
    fig.suptitle(f"afo-gym tune --problem {problem.name}: {len(rows)} trials, TPE on Ray Tune",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _report(problem: Problem, best: dict[str, Any], design: dict[str, Any],
            evaluation: dict[str, Any], command: str, wall: float, n: int) -> str:
    names = [s.name for s in problem.train + problem.held_out]
    train = {s.name for s in problem.train}
    lines = ["# Observer tuning", "", f"`{command}`: {n} trials in {wall:.0f} s; best trial "
             f"{best['trial']} (objective {best['objective']:.4g}).", "",
             f"Design (`design.json`): `{json.dumps(design)}`", "",
             f"Objective per scenario (`--states {','.join(best['states'])}`: the RMS "
             "estimation errors over the error scales, the price of estimation for `price`); "
             "training scenarios marked *:", "",
             "| scenario | tuned | adaptation off | off / on | paper's design |",
             "|---|---|---|---|---|"]
    ev = evaluation
    for s in names:
        on, off = ev["tuned"][s], ev["adaptation_off"][s]
        lines.append(f"| {s}{' *' if s in train else ''} | {on:.4g} | {off:.4g} | "
                     f"{off / on:.2f} | {ev['paper'][s]:.4g} |")
    if "price" in ev:
        lines += ["", "Law (46): RMS heave acceleration (m/s²) fed x̂ (tuned), x and an EKF, "
                  "and the price of estimation (fed x̂ or EKF / fed x):", "",
                  "| scenario | fed x̂ | fed x | fed EKF | price tuned | price EKF |",
                  "|---|---|---|---|---|---|"]
        acc, price = ev["rms_heave_acc"], ev["price"]
        for s in names:
            lines.append(f"| {s}{' *' if s in train else ''} | {acc['estimate'][s]:.4g} | "
                         f"{acc['true'][s]:.4g} | {acc['ekf'][s]:.4g} | "
                         f"{price['estimate'][s]:.3g} | {price['ekf'][s]:.3g} |")
        lines.append(f"| mean | | | | {np.mean(list(price['estimate'].values())):.3g} | "
                     f"{np.mean(list(price['ekf'].values())):.3g} |")
    return "\n".join(lines) + "\n"


def _kappas(value: str) -> tuple[str, ...]:
    try:
        kappas = tuple(dict.fromkeys(kappa_id(v) for v in value.split(",") if v))
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None
    if not kappas:
        raise argparse.ArgumentTypeError("give at least one corrective term")
    return kappas


def parser() -> argparse.ArgumentParser:
    p = command_parser(__name__, __doc__)
    p.add_argument("--problem", choices=("example1", "half-car"), default="example1",
                   help="what to tune on: Example 1 (simulate_example1) or AFO-HalfCar-v0 under "
                        "law (46) fed x̂")
    p.add_argument("--trials", type=int, default=100, help="designs to try (Ray Tune trials)")
    p.add_argument("--kappas", type=_kappas, default=tuple(KAPPAS),
                   help="comma-separated corrective terms to search (ids or aliases; default: "
                        "all 15)")
    p.add_argument("--states", type=lambda v: tuple(s for s in v.split(",") if s), default=None,
                   help="comma-separated states whose RMS estimation errors are the objective "
                        "(default: x2 for example1); for half-car also 'price', the price of "
                        "estimation of law (46) (its default)")
    p.add_argument("--no-universes", dest="universes", action="store_false",
                   help="keep the membership universes (search the constants only); Example "
                        "1's design then has no membership_scale, which AFO-MassSpringDamper-v0 "
                        "does not take")
    p.add_argument("--seed", type=seed, default=0, help="seed of the TPE sampler")
    p.add_argument("--concurrency", type=int, default=2, help="trials run at the same time")
    p.add_argument("--cpus", type=int, default=2,
                   help="CPUs of the local Ray started without --address (one per trial)")
    p.add_argument("--address", default=None,
                   help="join the Ray cluster at this address ('auto', 'ray://host:10001', "
                        "...) instead of starting one; its nodes need afo-gym installed")
    p.add_argument("--storage", type=Path, default=None, metavar="DIR",
                   help="Ray Tune's experiment folder (default: OUT/ray; on a multi-node "
                        "cluster a path every node sees)")
    p.add_argument("--smoke", action="store_true",
                   help="3 tiny trials (Example 1: 5.5 s runs; half-car: 200 steps, 1 seed) "
                        "for tests: seconds plus ray.init")
    return p


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = parser()
    args = p.parse_args(argv)
    problem = _problems()[args.problem]
    if args.smoke:
        args.trials = 3
    if args.trials < 1 or args.concurrency < 1 or args.cpus < 1:
        p.error("--trials, --concurrency and --cpus must be >= 1")
    args.states = args.states or problem.default_states
    bad = [s for s in args.states if s not in problem.states]
    if bad:
        p.error(f"--states: unknown state(s) {bad} of {args.problem}; valid: "
                f"{list(problem.states)}")
    args.storage = args.storage or args.out / "ray"
    return args


def main(argv: list[str] | None = None) -> Path:
    args = parse_args(argv)
    command = "afo-gym tune " + shlex.join(sys.argv[1:] if argv is None else argv)
    load_ray("tune", "ray.tune", "optuna")
    problem = _problems()[args.problem]
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    with ray_session("tune", args.address, args.cpus):
        rows = run_search(problem, args)
    wall = time.perf_counter() - start
    write_trials(rows, args.out / "trials.csv")
    best = min(rows, key=lambda r: (r["objective"], r["trial"]))
    params = {k: best[k] for k in ("kappa", "k", *SPACE, *problem.scale_names)
              if k in best and not (isinstance(best[k], float) and math.isnan(best[k]))}
    design = problem.design(params)
    (args.out / "design.json").write_text(json.dumps(design, indent=2) + "\n")
    print(f"{len(rows)} trials in {wall:.0f} s; best {best['objective']:.4g} -> "
          f"{args.out / 'design.json'}; evaluating on the held-out scenarios")
    evaluation = evaluate_design(problem, design, args.states, args.smoke)
    summary = {"command": command, "problem": problem.name, "states": list(args.states),
               "trials": len(rows), "wall_s": round(wall, 1), "best_trial": best["trial"],
               "objective": best["objective"], "design": design,
               "train": [s.name for s in problem.train],
               "held_out": [s.name for s in problem.held_out], **evaluation}
    (args.out / "best.json").write_text(json.dumps(summary, indent=2) + "\n")
    (args.out / "report.md").write_text(_report(problem, {**best, "states": args.states},
                                                design, evaluation, command, wall, len(rows)))
    plot_search(rows, problem, args.out / "search.png")
    print(f"wrote {args.out}: trials.csv, design.json, best.json, report.md, search.png")
    return args.out
