"""The installed commands: dispatcher, --help of every command, the scripts/ shims, the
reproduction's files, the package version and the first-use compile notice."""

from __future__ import annotations

import ast
import csv
import importlib
import importlib.metadata
import os
import re
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

import afo_gym
from afo_gym import cli
from afo_gym.commands import load_sb3, reproduce
from afo_gym.plugins import Tag, compile_notice

ROOT = Path(__file__).resolve().parents[1]
#: Command → the script of a checkout that is its shim.
COMMANDS = {"reproduce": "reproduce_paper", "train": "train_sb3", "evaluate": "evaluate",
            "benchmark": "benchmark", "bench-core": "bench_core", "bench-envs": "bench_envs",
            "learning-curves": "plot_learning_curves", "bench-imex": "bench_imex",
            "soak": "soak", "tune": "tune_observer", "wrapped": "wrapped"}


def module(command: str):
    return importlib.import_module(f"afo_gym.commands.{command.replace('-', '_')}")


def run(*args: str, env: dict[str, str] | None = None, cwd: Path | None = None
        ) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, env=env, cwd=cwd, timeout=300)


def test_the_dispatcher_lists_every_command_with_its_docstring(capsys):
    listed = cli.available()
    assert set(COMMANDS) <= set(listed)
    for name in COMMANDS:
        doc = module(name).__doc__
        assert listed[name] == doc.splitlines()[0] and listed[name].endswith(".")
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(cli.USAGE) and all(f"  {name} " in out for name in COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_help_explains_every_option(command, capsys):
    p = module(command).parser()
    assert p.prog == f"afo-gym {command}"
    undocumented = [a.dest for a in p._actions if not a.help]
    assert undocumented == []
    out_default = next(a.default for a in p._actions if a.dest == "out")
    assert out_default == Path("results", command.replace("-", "_"))  # under the cwd
    with pytest.raises(SystemExit) as done:
        cli.main([command, "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: afo-gym {command}")
    for action in p._actions:
        assert all(opt in text for opt in action.option_strings)
    for action in p._actions:  # a flag's default ("--no-x ... (default: True)") would mislead
        if action.nargs == 0 and action.option_strings and action.dest != "help":
            shown = p.formatter_class("prog")._get_help_string(action)
            assert "(default:" not in shown, action.option_strings


def test_unknown_command_and_bad_arguments_are_named(capsys):
    assert cli.main(["no-such-command"]) == 2
    assert "unknown command 'no-such-command'" in capsys.readouterr().err
    assert cli.main(["os.path"]) == 2
    with pytest.raises(SystemExit) as done:
        cli.main(["bench-core", "--steps", "0"])
    assert done.value.code == 2 and "--steps and --rounds must be >= 1" in capsys.readouterr().err


def test_train_and_evaluate_refuse_bad_arguments_before_writing_anything(tmp_path, capsys):
    out = tmp_path / "run"
    for kwargs, named in (('{"foo": 1}', "unexpected keyword argument 'foo'"),
                          ('{"noise_std": -1}', "noise_std")):
        with pytest.raises(SystemExit) as done:
            cli.main(["train", "--env", "AFO-MassSpringDamper-v0", "--env-kwargs", kwargs,
                      "--out", str(out)])
        assert done.value.code == 2 and named in capsys.readouterr().err
    with pytest.raises(SystemExit) as done:
        cli.main(["train", "--env", "AFO-NoSuchEnv-v0", "--out", str(out)])
    assert done.value.code == 2 and "AFO-NoSuchEnv" in capsys.readouterr().err
    assert not out.exists()  # no settings.json of a run that never started
    with pytest.raises(SystemExit, match=r"^afo-gym evaluate: --model .*holds no model\.zip"):
        cli.main(["evaluate", "--model", str(tmp_path / "none"), "--out", str(out)])


#: Values that hung, crashed after --out was made, wrote NaN or silently meant the default:
#: (command, arguments, the flag that the refusal names).
BAD_VALUES = [
    ("bench-envs", ["--seconds", "nan"], "--seconds"),
    ("bench-envs", ["--seconds", "inf"], "--seconds"),
    ("benchmark", ["--scenarios", ""], "--scenarios"),
    ("benchmark", ["--observers", ""], "--observers"),
    ("benchmark", ["--max-episode-steps", "0"], "--max-episode-steps"),
    ("benchmark", ["--env-kwargs", '{"bogus": 1}'], "--env-kwargs"),
    ("benchmark", ["--models", "/nonexistent"], "--models"),
    ("evaluate", ["--model", "/nonexistent", "--max-episode-steps", "0"],
     "--max-episode-steps"),
    ("evaluate", ["--model", "/nonexistent", "--scenarios", ""], "--scenarios"),
    ("train", ["--checkpoint-freq", "0"], "--checkpoint-freq"),
    ("train", ["--checkpoint-freq", "-1"], "--checkpoint-freq"),
    ("train", ["--eval-freq", "0"], "--eval-freq"),
    ("train", ["--eval-episodes", "0"], "--eval-episodes"),
    ("train", ["--seed", "-1"], "--seed"),
    ("train", ["--seeds", "0,-1"], "--seeds"),
    ("wrapped", ["train", "--eval-episodes", "0"], "--eval-episodes"),
    ("wrapped", ["train", "--steps", "0"], "--steps"),
    ("wrapped", ["train", "--seeds", "-1"], "--seeds"),
    ("wrapped", ["bench", "--rounds", "0"], "--rounds"),
    ("wrapped", ["bench", "--bench-steps", "0"], "--bench-steps"),
    ("wrapped", ["bench", "--bench-steps", "-1"], "--bench-steps"),
    ("tune", ["--seed", "-1"], "--seed"),
    ("tune", ["--kappas", ""], "--kappas"),
    ("soak", ["--envs", ""], "--envs"),
    ("bench-imex", ["--kappas", ""], "--kappas"),
]


def refusal(argv: list[str], capsys) -> str:
    """The error line of ``afo-gym ARGV``, which must exit with status 2 (the usage line above
    it names every flag, so only this line shows which one was refused)."""
    with pytest.raises(SystemExit) as done:
        cli.main(argv)
    assert done.value.code == 2
    return capsys.readouterr().err.strip().splitlines()[-1]


@pytest.mark.parametrize("command, argv, flag", BAD_VALUES)
def test_bad_values_are_refused_by_name_before_any_output(command, argv, flag, tmp_path,
                                                          capsys):
    out = tmp_path / "out"
    error = refusal([command, *argv, "--out", str(out), "--no-progress"], capsys)
    assert error.startswith(f"afo-gym {command}: error:") and flag in error
    assert not out.exists()


def test_learning_curves_refuses_a_baseline_that_is_not_finite(tmp_path, capsys):
    run_dir, out = tmp_path / "run", tmp_path / "out"
    run_dir.mkdir()
    np.savez(run_dir / "evaluations.npz", timesteps=[0, 1], results=[[0.0], [1.0]])
    for value in ("nan", "inf"):
        error = refusal(["learning-curves", str(run_dir), "--baseline", value, "--out",
                         str(out)], capsys)
        assert "--baseline" in error
    assert not out.exists()


def test_sb3_commands_name_the_missing_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "agents.sb3", None)  # as if SB3 were not installed
    with pytest.raises(SystemExit, match=r'afo-gym train needs .*pip install "afo-gym\[sb3\]"'):
        load_sb3("train")


def test_console_script_and_python_m_run_the_dispatcher():
    script = Path(sysconfig.get_path("scripts")) / "afo-gym"
    assert script.exists(), "reinstall: pip install -c constraints.txt -e '.[dev]'"
    done = run(str(script), "--version")
    assert done.returncode == 0 and done.stdout.strip() == f"afo-gym {afo_gym.__version__}"
    done = run(sys.executable, "-m", "afo_gym", "bench-envs", "--help")
    assert done.returncode == 0 and done.stdout.startswith("usage: afo-gym bench-envs")


@pytest.mark.parametrize("command, script", COMMANDS.items())
def test_scripts_are_shims_of_the_commands(command, script):
    tree = ast.parse((ROOT / "scripts" / f"{script}.py").read_text())
    doc, imp, guard = tree.body
    assert isinstance(doc, ast.Expr) and f"afo-gym {command}" in doc.value.value
    assert isinstance(imp, ast.ImportFrom) and [a.name for a in imp.names] == ["main"]
    assert imp.module == f"afo_gym.commands.{command.replace('-', '_')}"
    assert ast.unparse(guard) == "if __name__ == '__main__':\n    main()"


def test_the_shims_cover_every_script_and_nothing_edits_sys_path():
    assert {p.stem for p in (ROOT / "scripts").glob("*.py")} == set(COMMANDS.values())
    done = run(sys.executable, str(ROOT / "scripts" / "benchmark.py"), "--help")
    assert done.returncode == 0 and done.stdout.startswith("usage: afo-gym benchmark")
    needle = "sys.path." + "insert("
    for path in [*ROOT.glob("scripts/*.py"), *ROOT.glob("tests/*.py"),
                 *ROOT.glob("afo_gym/**/*.py"), *ROOT.glob("agents/*.py")]:
        assert needle not in path.read_text(), path


def test_reproduce_quick_writes_the_figures_and_tables_without_timings(tmp_path):
    out = reproduce.main(["--quick", "--no-progress", "--out", str(tmp_path / "rep")])
    names = {p.name for p in out.iterdir()}
    assert names == {"metrics.md", "metrics.csv", "ex1_fig4.png", "ex2_heave_comparison.png",
                     "ex2_fuzzy.png", *(f"{c.key}.png" for c in reproduce.CASES[1:])}
    assert all((out / n).stat().st_size > 0 for n in names)
    with (out / "metrics.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [(r["case"], r["adaptation"]) for r in rows] == [
        (c.key, str(a)) for c in reproduce.CASES for a in (True, False)]
    assert not [k for k in rows[0] if "wall" in k or k.endswith("_s") and k != "window_s"]
    assert all(r["status"] == "0" and float(r["rms_e_x1" if r["case"] == "ex1" else "rms_e_z"])
               > 0 for r in rows)
    md = (out / "metrics.md").read_text()
    assert "Generated by `afo-gym reproduce`" in md and "| NOT PAPER" not in md
    assert all(c.label in md for c in reproduce.CASES) and " s |" not in md


def test_the_version_is_the_package_metadata_of_pyproject():
    pyproject = (ROOT / "pyproject.toml").read_text()
    versions = re.findall(r'^version = "(.+)"$', pyproject, re.MULTILINE)
    assert len(versions) == 1 and "dynamic" not in pyproject  # one place: [project]
    assert afo_gym.__version__ == importlib.metadata.version("afo-gym") == versions[0]
    assert (Path(afo_gym.__file__).parent / "py.typed").exists()


def test_compile_notice_names_the_function_the_plugins_and_the_cache():
    from afo_gym.sim import _advance_range

    tag = Tag("plant", "toy", "0123456789ab")
    line = compile_notice(_advance_range, (tag.numba_type, tag.numba_type))
    assert line.startswith("afo-gym: compiling afo_gym.sim._advance_range (plant toy, plant "
                           "toy) with numba")
    assert line.endswith(f"cached in {_advance_range._cache._cache_path} (set NUMBA_CACHE_DIR "
                         "to move it)")
    assert "\n" not in line


def test_compile_notice_finds_the_plugins_inside_an_env_steps_bundle():
    from numba import types

    from afo_gym.bundle import BundleType
    from afo_gym.envs.batch import _step_bundle

    plant, task = Tag("plant", "toy", "0123456789ab"), Tag("task", "chase", "0123456789ab")
    inner = BundleType([("tags", types.Tuple((plant.numba_type, task.numba_type))),
                        ("sim", types.Tuple((types.float64[:],))), ("substeps", types.int64)])
    line = compile_notice(_step_bundle, (inner, types.int64))
    assert line.startswith("afo-gym: compiling afo_gym.envs.batch._step_bundle (plant toy, task "
                           "chase) with numba")


NOTICE_PROBE = """
import numba
import tiny
from afo_gym.plugins import entry_point

sig = (numba.float64, numba.float64)
cached = tiny.add._cache.load_overload(sig, tiny.add.targetctx) is not None
print("cached before" if cached else "not cached before")
assert entry_point(tiny.add, 1.0, 2.0)(1.0, 2.0) == 3.0
"""


def test_first_use_prints_one_notice_and_a_cache_hit_none(tmp_path):
    """A tiny kernel in a fresh NUMBA_CACHE_DIR: the first process compiles it (one notice
    line on stderr naming the cache folder), the second loads it from there (silent)."""
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "tiny.py").write_text(
        "import numba\n\n\n@numba.njit(cache=True)\ndef add(a, b):\n    return a + b\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"),
               PYTHONPATH=os.pathsep.join(filter(None, [str(tmp_path / "src"),
                                                         os.environ.get("PYTHONPATH")])))
    first = run(sys.executable, "-c", NOTICE_PROBE, env=env)
    second = run(sys.executable, "-c", NOTICE_PROBE, env=env)
    assert first.returncode == second.returncode == 0, first.stderr + second.stderr
    assert first.stdout.strip() == "not cached before"
    notices = [ln for ln in first.stderr.splitlines() if ln.startswith("afo-gym: compiling")]
    assert len(notices) == 1 and notices[0].startswith("afo-gym: compiling tiny.add with numba")
    assert f"cached in {tmp_path / 'cache'}" in notices[0]
    assert second.stdout.strip() == "cached before"
    assert "afo-gym:" not in second.stderr
