"""Reproduce Section 5 of Boulkroune et al. (2014): Example 1 (Fig. 4), Example 2 (Figs. 6–11).

Runs Example 1 and the paper's three Example 2 cases (passive; law 46 on the true state; the
same with noisy outputs) plus law 46 fed the observer's estimate, each with adaptation on and
off, a few clearly labelled runs with constants other than the paper's (NOT PAPER) and the
tuned designs of :mod:`afo_gym.paper` (TUNED, ``tune_ex1_fig4c.png``: θᵀψ following f like
Fig. 4c; ``tune_ex2_estimate.png``; docs/tuning.md).  Writes PNG
figures, ``metrics.md`` and ``metrics.csv`` to ``--out``; ``--dt-study`` adds the step-size
study (``dt_study.md``, ``ex1_dt_study.png``).  Timings go to the console only, so the
files depend on the code alone.

    afo-gym reproduce                         # into results/reproduce
    afo-gym reproduce --out docs/figures      # the README's figures (from a checkout)
    afo-gym reproduce --dt-study              # also the step-size study
    afo-gym reproduce --quick --out /tmp/x    # the paper's cases only
"""

from __future__ import annotations

import argparse
import csv
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from afo_gym.commands import command_parser  # noqa: E402
from afo_gym.paper import (  # noqa: E402
    EXAMPLE1_MU,
    EXAMPLE2_NOISE_STD,
    TUNED_EXAMPLE1,
    TUNED_HALF_CAR,
    SimulationResult,
    simulate_example1,
    simulate_example2,
)
from afo_gym.plants.half_car import rhs_batch  # noqa: E402

EX1_T0, EX2_T0 = 5.0, 1.0  # start of the "after the transient" window (s)
EX1_STATES = ("x1", "x2")
EX2_STATES = ("z", "z_dot", "theta", "theta_dot", "z_uf", "z_uf_dot", "z_ur", "z_ur_dot")
EX2_LABELS = ("heave z (m)", "heave velocity ż (m/s)", "pitch θ (rad)", "pitch velocity θ̇ (rad/s)",
              "front wheel z_uf (m)", "front wheel velocity (m/s)", "rear wheel z_ur (m)",
              "rear wheel velocity (m/s)")


@dataclass(frozen=True)
class Case:
    """One reproduction run; ``paper`` is False for constants other than the paper's."""

    key: str
    label: str
    example: int
    args: tuple = ()
    kwargs: dict[str, Any] = field(default_factory=dict)
    paper: bool = True

    def run(self, adaptation: bool) -> SimulationResult:
        if self.example == 1:
            return simulate_example1(adaptation=adaptation, **self.kwargs)
        return simulate_example2(*self.args, adaptation=adaptation, **self.kwargs)


CASES = (
    Case("ex1", f"Ex. 1, T1.5 (μ = {EXAMPLE1_MU:g})", 1),
    Case("ex2_passive", "Ex. 2 passive (Figs. 6–7)", 2, ("passive",)),
    Case("ex2_true", "Ex. 2 law (46) on x (Figs. 8–9)", 2, ("backstepping", "true")),
    Case("ex2_noise", f"Ex. 2 law (46) on x, noise σ = {EXAMPLE2_NOISE_STD:g} (Figs. 10–11)", 2,
         ("backstepping", "true", EXAMPLE2_NOISE_STD)),
    Case("ex2_estimate", "Ex. 2 law (46) on x̂ (not in the paper)", 2,
         ("backstepping", "estimate")),
)
ALT_CASES = (
    Case("alt_ex1_k5", "NOT PAPER: Ex. 1, k = 5", 1, kwargs={"k": 5.0}, paper=False),
    Case("alt_ex1_highgain", "NOT PAPER: Ex. 1, T1.1, σ = 0.01, c₁ = 100", 1,
         kwargs={"kappa": "T1.1", "sigma": 0.01, "c1": 100.0}, paper=False),
    Case("alt_ex2_estimate_k30", "NOT PAPER: Ex. 2 law (46) on x̂, k = 30", 2,
         ("backstepping", "estimate"), {"k": 30.0}, paper=False),
    Case("alt_ex2_noise_k30", f"NOT PAPER: Ex. 2 law (46) on x, noise σ = "
         f"{EXAMPLE2_NOISE_STD:g}, k = 30", 2, ("backstepping", "true", EXAMPLE2_NOISE_STD),
         {"k": 30.0}, paper=False),
)

#: The tuned designs of afo_gym.paper (found by afo-gym tune, docs/tuning.md): NOT PAPER.
TUNED_CASES = (
    Case("tuned_ex1", "TUNED (NOT PAPER): Ex. 1, TUNED_EXAMPLE1", 1, kwargs=TUNED_EXAMPLE1,
         paper=False),
    Case("tuned_ex2_estimate", "TUNED (NOT PAPER): Ex. 2 law (46) on x̂, TUNED_HALF_CAR", 2,
         ("backstepping", "estimate"), TUNED_HALF_CAR, paper=False),
    Case("tuned_ex2_estimate_noise", f"TUNED (NOT PAPER): Ex. 2 law (46) on x̂, noise σ = "
         f"{EXAMPLE2_NOISE_STD:g}, TUNED_HALF_CAR", 2,
         ("backstepping", "estimate", EXAMPLE2_NOISE_STD), TUNED_HALF_CAR, paper=False),
)


def metrics(case: Case, adaptation: bool, res: SimulationResult) -> dict[str, Any]:
    """Estimation, approximation and ride metrics of one run (errors on the window t ≥ t0)."""
    ex1 = case.example == 1
    t0, names = (EX1_T0, EX1_STATES) if ex1 else (EX2_T0, EX2_STATES)
    win = res.t >= t0
    err = res.error[win]
    f_err = (res.f_hat - res.f)[win].reshape(int(win.sum()), -1)
    row: dict[str, Any] = {"case": case.key, "label": case.label, "paper": case.paper,
                           "adaptation": adaptation, "window_s": t0, "status": res.status}
    for i, name in enumerate(names):
        row[f"rms_e_{name}"] = float(np.sqrt(np.mean(err[:, i] ** 2)))
        row[f"max_e_{name}"] = float(np.abs(err[:, i]).max())
    for i in range(f_err.shape[1]):
        row[f"rms_fhat_minus_f_{i + 1}"] = float(np.sqrt(np.mean(f_err[:, i] ** 2)))
    row["theta_final"] = float(res.theta_norm[-1])
    row["theta_max"] = float(res.theta_norm.max())
    if not ex1:
        acc = rhs_batch(0.0, res.x, res.u, res.road)[:, 1]  # ẍ_s along the trajectory (eq. 44)
        row["peak_heave_m"] = float(np.abs(res.x[:, 0]).max())
        row["rms_heave_acc"] = float(np.sqrt(np.mean(acc**2)))
        row["peak_force_front_N"] = float(np.abs(res.u[:, 0]).max())
        row["peak_force_rear_N"] = float(np.abs(res.u[:, 1]).max())
    return row


def _fmt(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "on" if v else "off"
    if isinstance(v, float):
        return f"{v:.3g}"
    return "–" if v is None else str(v)


def _table(rows: list[dict[str, Any]], cols: list[tuple[str, str]]) -> list[str]:
    lines = ["| " + " | ".join(h for _, h in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(k)) for k, _ in cols) + " |")
    return lines


def write_tables(rows: list[dict[str, Any]], out: Path) -> None:
    """``metrics.csv`` (floats to 10 significant digits: the last bits of a run move with the
    CPU's SIMD width and the compiler, the file should not) and ``metrics.md``."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with open(out / "metrics.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        writer.writerows({k: f"{v:.10g}" if isinstance(v, float) else v for k, v in r.items()}
                         for r in rows)
    ex1 = [r for r in rows if r["case"].startswith(("ex1", "alt_ex1", "tuned_ex1"))]
    ex2 = [r for r in rows if r not in ex1]
    head = [("label", "case"), ("adaptation", "adapt.")]
    md = ["# Reproduction metrics", "",
          f"Generated by `afo-gym reproduce`. Errors ẽ = x̂ − x on t ≥ {EX1_T0:g} s "
          f"(Example 1) and t ≥ {EX2_T0:g} s (Example 2, which contains the rear bump at "
          "3–3.25 s); peak heave, heave acceleration and forces over the whole run. Rows "
          "marked NOT PAPER use constants other than the paper's.", "",
          "## Example 1 (t ≥ 5 s)", ""]
    md += _table(ex1, head + [(f"{s}_e_{n}", f"{s.upper()} ẽ_{n}") for s in ("rms", "max")
                              for n in EX1_STATES]
                 + [("rms_fhat_minus_f_1", "RMS θᵀψ − f"), ("theta_final", "‖θ‖ final"),
                    ("theta_max", "‖θ‖ max")])
    md += ["", "## Example 2: RMS estimation error (t ≥ 1 s)", ""]
    md += _table(ex2, head + [(f"rms_e_{n}", n) for n in EX2_STATES])
    md += ["", "## Example 2: max estimation error (t ≥ 1 s)", ""]
    md += _table(ex2, head + [(f"max_e_{n}", n) for n in EX2_STATES])
    md += ["", "## Example 2: fuzzy approximation and ride", ""]
    md += _table(ex2, head + [(f"rms_fhat_minus_f_{i}", f"RMS θ{i}ᵀψ − f{i}") for i in range(1, 5)]
                 + [("theta_final", "‖θ‖ final"), ("theta_max", "‖θ‖ max"),
                    ("peak_heave_m", "peak heave (m)"), ("rms_heave_acc", "RMS z̈ (m/s²)"),
                    ("peak_force_front_N", "peak f_f (N)"), ("peak_force_rear_N", "peak f_r (N)")])
    (out / "metrics.md").write_text("\n".join(md) + "\n")


def _pair(ax, t, truth, est, label):
    ax.plot(t, truth, ":", color="k", lw=1.4, label="true")
    ax.plot(t, est, "-", color="tab:red", lw=0.9, label="estimate")
    ax.set_ylabel(label)
    ax.grid(alpha=0.3)


def plot_example1(res: SimulationResult, res_off: SimulationResult, path: Path) -> None:
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    _pair(axes[0, 0], res.t, res.x[:, 0], res.x_hat[:, 0], "(a) x1 and x̂1")
    _pair(axes[0, 1], res.t, res.x[:, 1], res.x_hat[:, 1], "(b) x2 and x̂2")
    axes[0, 1].set_ylim(-2.5, 4.5)
    ax = axes[1, 0]
    ax.plot(res.t, res.f, ":", color="k", lw=1.4, label="f(x, u)")
    ax.plot(res.t, res.f_hat, "-", color="tab:red", lw=0.9, label="θᵀψ(η̂)")
    ax.set_ylabel("(c) θᵀψ(η̂) and f(x, u)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[1, 1]
    ax.plot(res.t, res.theta_norm, color="tab:blue")
    ax.set_ylabel("(d) ‖θ‖")
    ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    for a in axes[1]:
        a.set_xlabel("t (s)")
    gap = np.abs(res.x_hat[:, 1] - res_off.x_hat[:, 1]).max()
    fig.suptitle(f"Example 1 (Fig. 4): observer (42), μ = {EXAMPLE1_MU:g}, dt = "
                 f"{res.settings['dt']:g} s; adaptation off changes x̂2 by at most {gap:.2g}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_tuned_example1(res: SimulationResult, res_off: SimulationResult, path: Path) -> None:
    """Example 1 with TUNED_EXAMPLE1, adaptation on vs off: x2 and its estimates, ẽ2, and
    θᵀψ(η̂) against f (like Fig. 4c)."""
    fig, axes = plt.subplots(3, 1, figsize=(10, 8.5), sharex=True)
    win = res.t >= EX1_T0
    rms = [np.sqrt(np.mean(r.error[win, 1] ** 2)) for r in (res, res_off)]
    axes[0].plot(res.t, res.x[:, 1], ":", color="k", lw=1.4, label="x2 (true)")
    axes[0].plot(res.t, res.x_hat[:, 1], color="tab:red", lw=0.9, label="x̂2, adaptation on")
    axes[0].plot(res.t, res_off.x_hat[:, 1], color="tab:blue", lw=0.8, alpha=0.7,
                 label="x̂2, adaptation off")
    axes[0].set_ylim(-1.5, 1.5)
    axes[0].set_ylabel("(a) x2, x̂2")
    axes[1].plot(res.t, res.error[:, 1], color="tab:red", lw=0.9,
                 label=f"on: RMS {rms[0]:.3g} on t ≥ {EX1_T0:g} s")
    axes[1].plot(res.t, res_off.error[:, 1], color="tab:blue", lw=0.8, alpha=0.7,
                 label=f"off: RMS {rms[1]:.3g}")
    axes[1].set_ylim(-0.2, 0.2)
    axes[1].set_ylabel("(b) ẽ2 = x̂2 − x2")
    axes[2].plot(res.t, res.f, ":", color="k", lw=1.4, label="f(x, u)")
    axes[2].plot(res.t, res.f_hat, color="tab:red", lw=0.9, label="θᵀψ(η̂), adaptation on")
    axes[2].set_ylim(-6, 6)
    axes[2].set_ylabel("(c) θᵀψ(η̂) and f")
    axes[2].set_xlabel("t (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    obs = res.settings["observer"]
    fig.suptitle(f"Example 1, tuned design (NOT PAPER): {obs.kappa}, k = {obs.k:.3g}, c₁ = "
                 f"{obs.c1:.3g}, c₂ = {obs.c2:.3g}, σ = {obs.sigma:.2g}; adaptation off is "
                 f"{rms[1] / rms[0]:.1f}× worse", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_example2(res: SimulationResult, title: str, path: Path) -> None:
    fig, axes = plt.subplots(4, 2, figsize=(12, 10), sharex=True)
    for i in range(8):
        ax = axes[i % 4 if i < 4 else i - 4, 0 if i < 4 else 1]
        _pair(ax, res.t, res.x[:, i], res.x_hat[:, i], EX2_LABELS[i])
        if i in (4, 6):
            ax.plot(res.t, res.road[:, (i - 4) // 2], color="0.6", lw=0.8, label="road")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    axes[0, 1].legend(loc="upper right", fontsize=8)
    for a in axes[-1]:
        a.set_xlabel("t (s)")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_comparison(results: dict[str, SimulationResult], path: Path) -> None:
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    styles = {"ex2_passive": ("passive", "0.4"), "ex2_true": ("law (46) on x", "tab:blue"),
              "ex2_estimate": ("law (46) on x̂", "tab:red")}
    for key, (label, color) in styles.items():
        res = results[key]
        ax1.plot(res.t, res.x[:, 0], color=color, label=label)
        if key != "ex2_passive":
            ax2.plot(res.t, res.u[:, 0], color=color, label=f"front force, {label}")
            ax2.plot(res.t, res.u[:, 1], color=color, ls="--", label=f"rear force, {label}")
    ax1.set_ylabel("heave z (m)")
    ax2.set_ylabel("actuator force (N)")
    ax2.set_xlabel("t (s)")
    for a in (ax1, ax2):
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle("Example 2: passive vs active heave (adaptation on)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_fuzzy(res: SimulationResult, path: Path) -> None:
    fig, axes = plt.subplots(2, 2, figsize=(11, 6), sharex=True)
    for i, ax in enumerate(axes.ravel()):
        ax.plot(res.t, res.f[:, i], ":", color="k", lw=1.4, label=f"f{i + 1}")
        ax.plot(res.t, res.f_hat[:, i], color="tab:red", lw=0.9, label=f"θ{i + 1}ᵀψ(η̂)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    for a in axes[-1]:
        a.set_xlabel("t (s)")
    fig.suptitle("Example 2, law (46) on x̂: unknown functions f_i of eq. (45) and their fuzzy "
                 "estimates")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def dt_study(out: Path) -> None:
    """Example 1's step-size limit (docs/model.md §7) and Example 2's convergence in dt."""
    lines = ["# Step-size study", "", "Generated by `afo-gym reproduce --dt-study`.", "",
             "## Example 1 (t ≤ 8 s), against RK4 at dt = 2.5e-5 s, window t ≥ 5 s", "",
             "| method | dt (s) | RMS ẽ1 | max abs(ẽ1 − ẽ1 ref) | sign(ẽ1) as ref |",
             "|---|---|---|---|---|"]
    ref = simulate_example1(dt=2.5e-5, t_final=8.0, record_every=40)
    win = ref.t >= EX1_T0
    shown = {}
    for method in ("rk4", "euler"):
        for dt in (1e-4, 2e-4, 5e-4, 5.5e-4, 6.5e-4, 7e-4, 8e-4, 1e-3):
            res = simulate_example1(dt=dt, t_final=8.0, record_every=1, method=method)
            e1 = np.interp(ref.t[win], res.t, res.error[:, 0])
            e1_ref = ref.error[win, 0]
            lines.append(f"| {method} | {dt:g} | {np.sqrt(np.mean(e1**2)):.3g} | "
                         f"{np.abs(e1 - e1_ref).max():.2g} | "
                         f"{np.mean(np.sign(e1) == np.sign(e1_ref)):.1%} |")
            if method == "rk4" and dt in (1e-4, 1e-3):
                shown[dt] = res
    lines += ["", "## Example 2 (5 s), max abs difference of x and x̂ against RK4 at 1e-4 s", "",
              "| case | method | dt (s) | max abs Δx | max abs Δx̂ |", "|---|---|---|---|---|"]
    for args in (("passive",), ("backstepping", "true"), ("backstepping", "estimate")):
        fine = simulate_example2(*args, dt=1e-4, record_every=10)
        for method, dt in (("rk4", 1e-3), ("rk4", 5e-4), ("euler", 1e-3), ("euler", 1e-4)):
            res = simulate_example2(*args, dt=dt, method=method,
                                    record_every=int(round(1e-3 / dt)))
            lines.append(f"| {' '.join(args)} | {method} | {dt:g} | "
                         f"{np.abs(res.x - fine.x).max():.2g} | "
                         f"{np.abs(res.x_hat - fine.x_hat).max():.2g} |")
    (out / "dt_study.md").write_text("\n".join(lines) + "\n")
    fig, ax = plt.subplots(figsize=(10, 4))
    ax.plot(ref.t[win], ref.error[win, 0], "k", lw=1.5, label="RK4, dt = 2.5e-5 (reference)")
    for dt, color in ((1e-4, "tab:blue"), (1e-3, "tab:red")):
        m = shown[dt].t >= EX1_T0
        ax.plot(shown[dt].t[m], shown[dt].error[m, 0], color=color, lw=0.8,
                label=f"RK4, dt = {dt:g}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("ẽ1 = x̂1 − x1")
    ax.set_title("Example 1: above dt ≈ 7e-4 RK4 settles on a smooth but false ẽ1")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "ex1_dt_study.png", dpi=110)
    plt.close(fig)


def parser() -> argparse.ArgumentParser:
    p = command_parser(__name__, __doc__)
    p.add_argument("--dt-study", action="store_true",
                   help="also run the step-size study (dt_study.md, ex1_dt_study.png; about a "
                        "minute)")
    p.add_argument("--quick", action="store_true",
                   help="only the paper's cases: no NOT PAPER runs (a first look, or a test)")
    return p


def main(argv: list[str] | None = None) -> Path:
    args = parser().parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)

    start = time.perf_counter()
    simulate_example1(t_final=1e-3)  # compiles (or loads from cache) the core for both examples
    simulate_example2("backstepping", t_final=1e-2)
    print(f"JIT compile / cache load (first calls): {time.perf_counter() - start:.2f} s")

    cases = CASES if args.quick else CASES + ALT_CASES + TUNED_CASES
    runs = [(case, adaptation) for case in cases for adaptation in (True, False)]
    results = {(case.key, adaptation): case.run(adaptation) for case, adaptation in
               tqdm(runs, desc="reproduce", unit="run", disable=args.no_progress)}
    print(f"{'case':<62} {'adaptation':<10} {'sim (s)':>8}")
    for case, adaptation in runs:
        res = results[case.key, adaptation]
        flag = "" if res.status == 0 else f"  STATUS {res.status}"
        print(f"{case.label:<62} {'on' if adaptation else 'off':<10} {res.wall_time:8.3f}{flag}")
    paper = sum(results[c.key, a].wall_time for c, a in runs if c.paper)
    total = sum(r.wall_time for r in results.values())
    print(f"simulation: paper cases (adaptation on+off) {paper:.2f} s" + (
        "" if args.quick else f"; all {len(runs)} runs incl. NOT PAPER {total:.2f} s"))
    write_tables([metrics(case, a, results[case.key, a]) for case, a in runs], out)

    start = time.perf_counter()
    plot_example1(results["ex1", True], results["ex1", False], out / "ex1_fig4.png")
    for case in CASES[1:]:
        plot_example2(results[case.key, True], f"{case.label}: truth (dotted) vs estimate",
                      out / f"{case.key}.png")
    plot_comparison({c.key: results[c.key, True] for c in CASES[1:]},
                    out / "ex2_heave_comparison.png")
    plot_fuzzy(results["ex2_estimate", True], out / "ex2_fuzzy.png")
    if not args.quick:
        plot_tuned_example1(results["tuned_ex1", True], results["tuned_ex1", False],
                            out / "tune_ex1_fig4c.png")
        plot_example2(results["tuned_ex2_estimate", True], f"{TUNED_CASES[1].label}: truth "
                      "(dotted) vs estimate", out / "tune_ex2_estimate.png")
    print(f"plotting: {time.perf_counter() - start:.2f} s")
    if args.dt_study:
        start = time.perf_counter()
        dt_study(out)
        print(f"step-size study: {time.perf_counter() - start:.2f} s")
    print(f"wrote {out}: metrics.md, metrics.csv and figures")
    return out
