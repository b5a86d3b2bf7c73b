"""The layers below the envs know nothing of Gymnasium (the package root only registers)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "afo_gym"
#: The layers above the core: the envs and the env wrappers, and the commands (which sit on
#: top of everything).
UPPER = ("envs", "wrappers", "commands")
CORE = sorted(p for p in PACKAGE.rglob("*.py")
              if not set(UPPER) & set(p.relative_to(PACKAGE).parts)
              and p.name not in ("__init__.py", "__main__.py", "cli.py")
              or p.parent.name == "plants")


def imported_modules(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module.split(".")[0] if node.level == 0 else "")
    return names


@pytest.mark.parametrize("path", CORE, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_core_module_does_not_import_gymnasium(path):
    assert {"gymnasium", "gym", "stable_baselines3", "agents"}.isdisjoint(
        imported_modules(path))


@pytest.mark.parametrize("path", sorted(p for p in PACKAGE.rglob("*.py")
                                        if "commands" not in p.relative_to(PACKAGE).parts
                                        and p.name not in ("cli.py", "__main__.py")),
                         ids=lambda p: str(p.relative_to(PACKAGE)))
def test_nothing_below_the_commands_imports_them_or_the_agents(path):
    source = path.read_text()
    assert "afo_gym.commands" not in source and "import agents" not in source \
        and "from agents" not in source


def test_the_core_modules_are_all_checked():
    names = {p.name for p in CORE}
    assert {"fuzzy.py", "observer.py", "sim.py", "roads.py", "control.py", "paper.py",
            "ekf.py", "metrics.py", "half_car.py", "mass_spring_damper.py"} <= names
