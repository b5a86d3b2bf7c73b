"""Accuracy of the IMEX integrator against explicit RK4 for all 15 corrective terms.

    afo-gym bench-imex [--scenarios bump,iso_C_25,mass_1.2] [--seeds 2] [--out DIR]

For every κ of Tables 1–2 it runs the same problems twice, by IMEX at the envs' control-rate
step and by explicit RK4 at a step well inside RK4's stability limit, and compares them:

* **Smooth κ** — the largest deviation of each estimate, over the run, as a fraction of that
  estimate's range (target < 2 %), on the paper's cases (Example 1 with IMEX at 10 ms against
  RK4 at ¼ of its stable step ≤ 1e-4 s, or IMEX at 1e-4 s for the sinh terms, which no
  explicit step integrates from the paper's initial error; Example 2 passive on the bump with
  IMEX at 2.5 ms) and on the benchmark's scenarios (AFO-HalfCar-v0, law (46) fed x̂, IMEX at
  2.5 ms against RK4 at ¼ of the stable step, both with the 5 ms zero-order hold of the env).
* **Sign and power terms** — against RK4 at 1e-5 s: the RMS estimation error of the
  unmeasured (velocity) states (target within 10 %) and the sign flips of ẽ1 per second
  (target: ≥ 10× fewer where RK4 chatters).

Writes ``bench_imex.md`` (the tables) and ``bench_imex.json`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np
from tqdm import tqdm

from afo_gym.commands import command_parser
from afo_gym.observer import KAPPAS
from afo_gym.paper import example1_observer, example2_observer, simulate_example1
from afo_gym.plants import HALF_CAR
from afo_gym.roads import BumpRoad
from afo_gym.sim import Simulator, Status
from agents.harness import SCENARIOS, backstepping, rollout

ENV_ID = "AFO-HalfCar-v0"
ENV_DT, FINE_DT = 2.5e-3, 1e-5  # the envs' step; the non-smooth terms' RK4 reference
MAX_DEVIATION, MAX_RMS_CHANGE, MIN_FLIP_FACTOR = 0.02, 0.10, 10.0


def _fine_step(stable: float, period: float, cap: float) -> float:
    """A quarter of RK4's stable step (at most ``cap``) dividing ``period``."""
    return period / int(np.ceil(period / min(stable / 4.0, cap)))


def _deviation(est: np.ndarray, ref: np.ndarray) -> float:
    """max_t |est − ref| / range(ref), worst estimate (states with a range)."""
    span = np.ptp(ref, axis=0)
    ok = span > 0
    return float((np.abs(est - ref).max(axis=0)[ok] / span[ok]).max())


def _flips(e1: np.ndarray, duration: float) -> float:
    """Sign changes of ẽ1 per second between non-zero values (an exact 0 is sliding)."""
    s = np.sign(e1)
    s = s[s != 0]
    return float(np.sum(np.diff(s) != 0)) / duration


def example1(kid: str) -> dict[str, Any]:
    """Example 1 (20 s): IMEX at 10 ms against RK4 (¼ stable step, ≤ 1e-4 s)."""
    obs = example1_observer(kappa=kid)
    fine = FINE_DT if not np.isfinite(obs.stable_step()) else _fine_step(
        obs.stable_step(), 1e-2, 1e-4)
    ref = simulate_example1(kappa=kid, dt=fine, record_every=int(round(1e-2 / fine)))
    reference = "rk4"
    if ref.status != Status.OK:  # sinh: no explicit step is stable from the paper's x̂(0)
        ref = simulate_example1(kappa=kid, dt=1e-4, method="imex", record_every=100)
        reference = "imex"
    res = simulate_example1(kappa=kid, dt=1e-2, method="imex", record_every=1)
    n = min(len(ref.t), len(res.t))
    return {"deviation": _deviation(res.x_hat[:n], ref.x_hat[:n]), "reference": reference,
            "ok": res.status == Status.OK and ref.status == Status.OK}


def passive_bump(kid: str, dt: float, method: str, t_final: float = 5.0
                 ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Example 2 passive on the paper's bump, states every 2.5 ms."""
    n = int(round(t_final / dt))
    road = BumpRoad().sample(np.arange(2 * n + 3) * (dt / 2))
    sim = Simulator(HALF_CAR, example2_observer(kappa=kid), 1, dt, method)
    sim.reset(np.zeros(8), np.zeros(8), road=road[None])
    rec = sim.advance(n, record_every=int(round(ENV_DT / dt)))
    return rec.x[:, 0], rec.x_hat[:, 0], bool(sim.status[0] == Status.OK)


def scenario(kid: str, name: str, seeds: list[int], **kw: Any) -> list[dict[str, np.ndarray]]:
    """Law (46) fed x̂ on a benchmark scenario: true states and estimates per control step."""
    env_kwargs = {**SCENARIOS[name], "kappa": kid, **kw}
    out = []
    for r in rollout(ENV_ID, env_kwargs, backstepping, seeds):
        x = r.signals["state"]
        out.append({"x": x, "x_hat": x + r.signals["estimation_error"],
                    "terminated": r.terminated})
    return out


def bench_kappa(kid: str, scenarios: list[str], seeds: list[int]) -> dict[str, Any]:
    """Every comparison of one κ (module docstring)."""
    variant = KAPPAS[kid]
    smooth = variant.kind != "sliding, non-smooth"
    obs = example2_observer(kappa=kid)
    row: dict[str, Any] = {"kappa": kid, "alias": variant.alias, "smooth": smooth}
    if smooth:
        fine = _fine_step(obs.stable_step(), ENV_DT, 5e-4)  # divides the control period too
        ex1 = example1(kid)
        row["example1"], row["example1_reference"] = ex1["deviation"], ex1["reference"]
        _, ref, _ = passive_bump(kid, fine, "rk4")
        _, est, _ = passive_bump(kid, ENV_DT, "imex")
        row["example2_passive"] = _deviation(est, ref)
        for name in scenarios:
            refs = scenario(kid, name, seeds, method="rk4", dt=fine)
            ests = scenario(kid, name, seeds, method="imex", dt=ENV_DT)
            row[name] = max(_deviation(e["x_hat"][:len(r["x_hat"])], r["x_hat"][:len(e["x_hat"])])
                            for e, r in zip(ests, refs, strict=True))
        row["worst"] = max(v for k, v in row.items() if k in ["example1", "example2_passive",
                                                                *scenarios])
        row["met"] = row["worst"] < MAX_DEVIATION
        return row
    x_ref, xh_ref, _ = passive_bump(kid, FINE_DT, "rk4")
    x, xh, _ = passive_bump(kid, ENV_DT, "imex")
    vel, meas = [1, 3, 5, 7], [0, 2, 4, 6]
    rms_ref = np.sqrt(np.mean((xh_ref - x_ref)[:, vel] ** 2, axis=0))
    rms = np.sqrt(np.mean((xh - x)[:, vel] ** 2, axis=0))
    flips_ref = max(_flips((xh_ref - x_ref)[:, i], 5.0) for i in meas)
    flips = max(_flips((xh - x)[:, i], 5.0) for i in meas)
    row.update(rms_change=float(np.abs(rms / rms_ref - 1.0).max()), flips_rk4=flips_ref,
               flips_imex=flips, chatters=variant.term == "sign")
    row["met"] = row["rms_change"] < MAX_RMS_CHANGE and (
        flips_ref >= MIN_FLIP_FACTOR * max(flips, 1.0) if row["chatters"]
        else flips <= flips_ref + 1.0)
    return row


def tables(rows: list[dict[str, Any]], scenarios: list[str]) -> str:
    """The markdown tables of ``bench_imex.md``."""
    smooth = [r for r in rows if r["smooth"]]
    cols = ["example1", "example2_passive", *scenarios]
    out = ["# IMEX against explicit RK4", "",
           f"Smooth κ: largest deviation of an estimate / its range, IMEX at the control-rate "
           f"step against RK4 at ¼ of its stable step (target < {MAX_DEVIATION:.0%}).", "",
           "| κ | alias | " + " | ".join(cols) + " | met |", "|" + "---|" * (len(cols) + 3)]
    out += [f"| {r['kappa']} | {r['alias']} | " + " | ".join(
        f"{r[c]:.2%}" + ("†" if c == "example1" and r["example1_reference"] == "imex" else "")
        for c in cols) + f" | {'yes' if r['met'] else 'NO'} |" for r in smooth]
    if any(r["example1_reference"] == "imex" for r in smooth):
        out += ["", "† sinh: from the paper's x̂(0) (ẽ1 = 0.5, k_o ẽ1 clipped at 30) κ's slope "
                "reaches μ k_o cosh 30 ≈ 5e15 and no explicit step is stable (RK4 at 1e-4 s "
                "diverges): the reference is IMEX at 1e-4 s."]
    out += ["", f"Sign and power terms: IMEX at {ENV_DT * 1e3:g} ms against RK4 at "
            f"{FINE_DT:g} s, Example 2 passive on the bump (target: RMS velocity errors within "
            f"{MAX_RMS_CHANGE:.0%}; ẽ1 sign flips ≥ {MIN_FLIP_FACTOR:g}× fewer where RK4 "
            "chatters).", "",
            "| κ | alias | RMS change | ẽ1 flips/s RK4 1e-5 s | ẽ1 flips/s IMEX | met |",
            "|---|---|---|---|---|---|"]
    out += [f"| {r['kappa']} | {r['alias']} | {r['rms_change']:.1%} | {r['flips_rk4']:.1f} | "
            f"{r['flips_imex']:.1f} | {'yes' if r['met'] else 'NO'} |"
            for r in rows if not r["smooth"]]
    return "\n".join(out) + "\n"


def parser() -> argparse.ArgumentParser:
    p = command_parser(__name__, __doc__)
    p.add_argument("--kappas", type=lambda v: [k for k in v.split(",") if k],
                   default=list(KAPPAS), help="comma-separated subset of the 15 ids")
    p.add_argument("--scenarios", type=lambda v: [s for s in v.split(",") if s],
                   default=["bump", "iso_C_25", "mass_1.2"],
                   help=f"benchmark scenarios for the smooth κ (of {list(SCENARIOS)})")
    p.add_argument("--seeds", type=int, default=2, help="episodes per scenario: seeds 0..N-1")
    return p


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    p = parser()
    args = p.parse_args(argv)
    if not args.kappas:
        p.error("--kappas: give at least one κ id")
    bad = [k for k in args.kappas if k not in KAPPAS] + \
        [s for s in args.scenarios if s not in SCENARIOS]
    if bad or args.seeds < 1:
        p.error(f"unknown κ/scenario {bad} or --seeds < 1")
    rows = [bench_kappa(k, args.scenarios, list(range(args.seeds)))
            for k in tqdm(args.kappas, desc="bench-imex", unit="κ",
                          disable=args.no_progress)]
    text = tables(rows, args.scenarios)
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench_imex.md").write_text(text)
    (args.out / "bench_imex.json").write_text(json.dumps(rows, indent=2, default=float) + "\n")
    print(f"-> {args.out / 'bench_imex.md'}")
    return rows
