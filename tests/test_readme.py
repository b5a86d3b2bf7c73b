"""The README's Python examples of afo-gym run as printed: every ```python block that starts
with an import and reads ``info[...]`` (the torchrl and skrl ones are run by
tests/test_conventions.py; the others are excerpts of files tested where they live)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = [b for b in re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
          if b.startswith(("import ", "from ")) and "info[" in b]


def test_the_readme_has_runnable_examples():
    assert len(BLOCKS) >= 2


@pytest.mark.parametrize("block", BLOCKS, ids=[b.splitlines()[-1][:40] for b in BLOCKS])
def test_readme_example_runs_and_the_agent_sees_the_estimate(block, capsys):
    """What the agent got last is x̂ = x + (x̂ − x) from ``info`` (float32 rounding)."""
    scope: dict = {}
    exec(compile(block, str(README), "exec"), scope)  # the README's own code
    info, obs = scope["info"], scope["obs"]
    x_hat = np.asarray(info["state"]) + np.asarray(info["estimation_error"])
    assert np.isfinite(x_hat).all()
    np.testing.assert_allclose(obs, x_hat, rtol=1e-5, atol=1e-6)
    assert capsys.readouterr().out  # it prints what it says it prints
