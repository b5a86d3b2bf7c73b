"""``afo-gym soak``: its --help, and a --smoke run that writes finite, complete results."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from afo_gym import cli
from afo_gym.commands import soak


def test_help_names_every_option(capsys):
    with pytest.raises(SystemExit) as caught:
        cli.main(["soak", "--help"])
    assert caught.value.code == 0
    out = capsys.readouterr().out
    for option in ("--steps", "--envs", "--num-envs", "--check-every", "--smoke", "--out",
                   "--no-progress"):
        assert option in out
    assert "results/soak" in out


def test_the_checkout_script_is_the_command():
    root = Path(__file__).resolve().parents[1]
    done = subprocess.run([sys.executable, str(root / "scripts" / "soak.py"), "--help"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.startswith("usage: afo-gym soak")


def test_smoke_run_reports_rates_memory_and_no_nonfinite_values(tmp_path, capsys):
    out = tmp_path / "soak"
    assert soak.main(["--smoke", "--num-envs", "4", "--out", str(out), "--no-progress"]) == 0
    result = json.loads((out / "soak.json").read_text())
    rows = result["results"]
    assert result["steps"] == soak.SMOKE_STEPS
    assert [(r["env"], r["kind"]) for r in rows] == [
        (e, k) for e in soak.DEFAULT_ENVS for k in ("single", "vector x4")]
    for r in rows:
        assert r["steps"] == soak.SMOKE_STEPS and r["nonfinite"] == 0
        assert r["steps_per_s"] > 0 and r["rss_end_mib"] > 0
        assert abs(r["rss_growth_mib"]) < 200  # no leak worth the name in 2000 steps
    assert rows[0]["episodes"] >= 1  # 2000 steps of 1000-step episodes: resets exercised
    assert "| AFO-HalfCar-v0 | single |" in (out / "summary.md").read_text()
    assert "env-steps/s" in capsys.readouterr().out


def test_bad_arguments_are_named(tmp_path, capsys):
    with pytest.raises(SystemExit):
        soak.main(["--envs", "No-Such-v0", "--out", str(tmp_path)])
    assert "No-Such-v0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        soak.main(["--steps", "0", "--out", str(tmp_path)])


def test_nonfinite_counting():
    import numpy as np

    assert soak.count_nonfinite(np.array([1.0, np.nan, np.inf]), 2.0, {"a": np.ones(2),
                                                                     "_mask": np.nan}) == 2
    assert soak.count_nonfinite(np.array([True]), np.int64(3)) == 0
