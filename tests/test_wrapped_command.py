"""``afo-gym wrapped``: the smoke run writes the tables, the baselines mean what they say."""

from __future__ import annotations

import json

import pytest

from afo_gym.cli import available
from afo_gym.commands.wrapped import VARIANTS, derivative_columns, main


def test_smoke_run_writes_every_variant_and_the_speed_table(tmp_path):
    main(["--smoke", "--tasks", "pendulum", "--out", str(tmp_path)])
    summary = (tmp_path / "summary.md").read_text()
    for variant in VARIANTS:
        assert f"| {variant} |" in summary
    runs = {v: json.loads((tmp_path / "AFO-Pendulum-v0" / v / "seed0" / "result.json")
                          .read_text()) for v in VARIANTS}
    assert runs["true"]["rms_derivative_error"] is None  # the truth has no estimation error
    # Pendulum-v1 integrates θ with the new θ̇: the backward difference is θ̇ (float32 obs).
    assert runs["fd"]["rms_derivative_error"][0] < 1e-5
    assert runs["afo"]["rms_derivative_error"][0] > 0.05
    assert all(len(r["returns"]) == 1 and r["returns"][0] < 0 for r in runs.values())
    bench = (tmp_path / "bench.md").read_text()
    assert "| AFO-Pendulum-v0 over Pendulum-v1 | 45 (8) |" in bench
    assert "| AFO-Pendulum-v0 over Pendulum-v1 | 729 (8) |" in bench and "interleaved" in bench
    model = tmp_path / "AFO-Pendulum-v0" / "afo" / "seed0" / "model.zip"
    stamp = model.stat().st_mtime_ns
    main(["train", "--smoke", "--tasks", "pendulum", "--variants", "afo", "--out",
          str(tmp_path)])
    assert model.stat().st_mtime_ns == stamp  # a finished run is not redone


def test_derivative_columns_are_the_states_after_each_chain_start():
    assert derivative_columns("AFO-Pendulum-v0") == [1]
    assert derivative_columns("AFO-InvertedPendulum-v0") == [1, 3]


def test_help_and_bad_names(capsys):
    assert "wrapped" in available()
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert all(word in out for word in ("train", "report", "bench", "--smoke", "--out"))
    for argv in (["--tasks", "cartpole"], ["--variants", "oracle"], ["fly"]):
        with pytest.raises(SystemExit) as done:
            main(argv)
        assert done.value.code == 2
