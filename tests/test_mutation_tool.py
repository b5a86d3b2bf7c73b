"""tools/mutation.py, the mutation check of the equations (docs/testing.md): its data file, how
it applies a mutant, and that every mutant still applies (``--check``).  The run itself is long
and not part of the suite."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tool():
    spec = importlib.util.spec_from_file_location("mutation_tool", ROOT / "tools" / "mutation.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_every_mutant_names_its_equation_and_a_file_of_the_package(tool):
    mutants, mapping = tool.load(tool.DEFAULT_MUTANTS)
    assert len(mutants) >= 100 and len({m.id for m in mutants}) == len(mutants)
    for m in mutants:
        assert m.equation and m.area and m.edits, m.id
        for e in m.edits:
            assert e.file.startswith("afo_gym/") and e.original != e.replacement, m.id
    for prefix, tests in mapping.items():
        assert prefix.startswith("afo_gym/") and all(t.startswith("tests/") for t in tests)


def test_every_mutant_applies_to_the_package_as_it_is(tool, capsys):
    """A rewrite that moves a mutated line must carry its mutant along (``--check``)."""
    mutants, _ = tool.load(tool.DEFAULT_MUTANTS)
    assert tool.check(ROOT, mutants) == 0, capsys.readouterr().out


def test_a_snippet_must_be_found_exactly_once(tool, tmp_path):
    """Found once: replaced; not found or found twice: an error message, never a silent kill."""
    (tmp_path / "m.py").write_text("a = 1\nb = a + 1\nc = a + 1\n")

    def mutant(original, replacement):
        return tool.Mutant("t", "area", "eq", (tool.Edit("m.py", original, replacement),))

    assert tool.apply(tmp_path, mutant("a = 1", "a = 2")) is None
    assert (tmp_path / "m.py").read_text().startswith("a = 2\n")
    assert "not found" in tool.apply(tmp_path, mutant("z = 9", "z = 8"))
    assert "2 times" in tool.apply(tmp_path, mutant("a + 1", "a - 1"))


def test_mapped_tests_come_first_and_the_rest_follow(tool):
    m = tool.Mutant("t", "area", "eq", (tool.Edit("afo_gym/plants/half_car.py", "x", "y"),))
    mapping = {"afo_gym/plants/": ["tests/test_plants.py", "tests/test_sim.py"],
               "afo_gym/sim.py": ["tests/test_sim.py"]}
    all_tests = ["tests/test_envs.py", "tests/test_plants.py", "tests/test_sim.py"]
    assert tool.ordered_tests(m, mapping, all_tests) == ["tests/test_plants.py",
                                                         "tests/test_sim.py"]
    assert tool.ordered_tests(None, mapping, all_tests) == []
