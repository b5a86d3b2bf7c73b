#!/usr/bin/env python
"""Mutation check of the model's equations: do the tests notice a wrong sign, term or constant?

Each mutant of ``tools/mutants.toml`` is one change of the equations (one edit, or a few
edits that make one mistake together, e.g. the same sign in the core and in the dense
reference).  For each, this script

1. copies the repository (the files git tracks plus the untracked ones it does not ignore; no
   ``__pycache__``, no numba cache), as snapshotted once when the check starts, into a
   temporary directory,
2. applies the mutant's edits there (each original snippet must occur exactly once in its
   file, else the mutant is an ERROR, not a kill: the code moved and the entry needs updating),
3. runs the test suite there with a fresh ``NUMBA_CACHE_DIR`` and the copy first on
   ``PYTHONPATH``: ``pytest -x``, the test files mapped to the mutated file first (``[map]``
   in the data file), then, unless ``--mapped``, every other test file,
4. calls the mutant KILLED if a test failed (or the run timed out), SURVIVED if the whole
   suite passed.

The working tree is never modified.  Before the mutants the unmutated copy must pass the same
suite (the baseline), else nothing is run.  Results go to ``results/mutation/<time>/``
(``summary.json``, ``summary.md``, one log per mutant); the score is killed / (killed +
survived), errors are listed apart.

    python tools/mutation.py --list                    # the mutants, by area
    python tools/mutation.py --check                   # every snippet still found? (seconds)
    python tools/mutation.py --workers 2               # the whole check (hours; niced)
    python tools/mutation.py --only 'pi-*' --mapped    # a few mutants, mapped tests only

Adding a mutant is one ``[[mutant]]`` entry in tools/mutants.toml (see its header).
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_MUTANTS = ROOT / "tools" / "mutants.toml"
# Never copied (besides what git ignores): caches and outputs.
SKIP_DIRS = {".git", "__pycache__", ".pytest_cache", ".ruff_cache", "runs", "results", "build",
             ".venv", "venv"}


@dataclass(frozen=True)
class Edit:
    file: str
    original: str
    replacement: str


@dataclass(frozen=True)
class Mutant:
    id: str
    area: str
    equation: str
    edits: tuple[Edit, ...]

    @property
    def files(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(e.file for e in self.edits))


@dataclass
class Result:
    id: str
    area: str
    equation: str
    verdict: str  # killed, survived, timeout, error
    detail: str = ""
    killed_by: str = ""
    seconds: float = 0.0
    runs: list[str] = field(default_factory=list)


# ---------------------------------------------------------------------------------------------
# The data file


def load(path: Path) -> tuple[list[Mutant], dict[str, list[str]]]:
    """The mutants and the map of source paths to the test files run first."""
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    mapping = {k: list(v) for k, v in data.get("map", {}).items()}
    mutants, seen = [], set()
    for entry in data.get("mutant", []):
        mid = entry["id"]
        if mid in seen:
            raise SystemExit(f"{path}: duplicate mutant id {mid!r}")
        seen.add(mid)
        if "edit" in entry:
            edits = tuple(Edit(e["file"], e["original"], e["replacement"]) for e in entry["edit"])
        else:
            edits = (Edit(entry["file"], entry["original"], entry["replacement"]),)
        for e in edits:
            if e.original == e.replacement:
                raise SystemExit(f"{path}: mutant {mid!r} replaces a snippet by itself")
        mutants.append(Mutant(mid, entry.get("area", "?"), entry.get("equation", ""), edits))
    return mutants, mapping


def select(mutants: list[Mutant], only: list[str], areas: list[str]) -> list[Mutant]:
    """Mutants whose id matches one of ``only`` (globs) and whose area one of ``areas``."""
    out = mutants
    if only:
        out = [m for m in out if any(fnmatch.fnmatchcase(m.id, p) for p in only)]
    if areas:
        out = [m for m in out if any(fnmatch.fnmatchcase(m.area, p) for p in areas)]
    return out


def apply(tree: Path, mutant: Mutant) -> str | None:
    """Apply the mutant's edits to ``tree``; an error message if a snippet is not found
    exactly once (nothing is left half-applied in that case: the tree is a throwaway copy)."""
    for e in mutant.edits:
        path = tree / e.file
        if not path.is_file():
            return f"{e.file}: no such file"
        text = path.read_text(encoding="utf-8")
        n = text.count(e.original)
        if n != 1:
            what = "not found (the code moved?)" if n == 0 else f"found {n} times (ambiguous)"
            return f"{e.file}: snippet {what}: {e.original.strip()[:70]!r}"
        path.write_text(text.replace(e.original, e.replacement), encoding="utf-8")
    return None


# ---------------------------------------------------------------------------------------------
# Copies and runs


def tracked_files(root: Path) -> list[str]:
    """The files of the repository: git's tracked + untracked-not-ignored, or a walk."""
    try:
        out = subprocess.run(["git", "ls-files", "-z", "-co", "--exclude-standard"], cwd=root,
                             capture_output=True, check=True).stdout
        files = [f for f in out.decode().split("\0") if f]
        return [f for f in files if (root / f).is_file()
                and not SKIP_DIRS & set(Path(f).parts)]
    except (OSError, subprocess.CalledProcessError):
        files = []
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames[:] = [d for d in dirnames if d not in SKIP_DIRS
                           and not d.endswith(".egg-info")]
            files += [os.path.relpath(os.path.join(dirpath, f), root) for f in filenames
                      if not f.endswith((".pyc", ".nbi", ".nbc"))]
        return files


def make_copy(root: Path, files: list[str], dest: Path) -> None:
    for f in files:
        target = dest / f
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(root / f, target)


def test_files(tree: Path) -> list[str]:
    return sorted(str(p.relative_to(tree)) for p in (tree / "tests").glob("test_*.py"))


def ordered_tests(mutant: Mutant | None, mapping: dict[str, list[str]], all_tests: list[str]
                  ) -> list[str]:
    """The test files mapped to the mutant's files (prefix match), in map order."""
    first: list[str] = []
    if mutant is not None:
        for f in mutant.files:
            for prefix, tests in mapping.items():
                if f == prefix or f.startswith(prefix.rstrip("/") + "/"):
                    first += [t for t in tests if t in all_tests and t not in first]
    return first


def run_env(tree: Path, cache: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE="1",
               MPLBACKEND="Agg", PYTHONHASHSEED="0")
    return env


class Runner:
    """Runs pytest in copies, one subprocess per call, killed as a group on timeout."""

    def __init__(self, nice: int, timeout: float, pytest_args: list[str]) -> None:
        self.nice, self.timeout, self.pytest_args = nice, timeout, pytest_args
        self._lock = threading.Lock()
        self._procs: set[subprocess.Popen] = set()

    def pytest(self, tree: Path, cache: Path, tests: list[str], log: Path
               ) -> tuple[int | None, str]:
        """(return code or None on timeout, output) of ``pytest -x`` on ``tests``."""
        cmd = [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
               "-o", "addopts=", *self.pytest_args, *tests]
        if self.nice:
            cmd = ["nice", "-n", str(self.nice), *cmd]
        with log.open("a", encoding="utf-8") as fh:
            fh.write(f"$ {' '.join(cmd)}\n")
            fh.flush()
            proc = subprocess.Popen(cmd, cwd=tree, env=run_env(tree, cache), stdout=fh,
                                    stderr=subprocess.STDOUT, start_new_session=True)
            with self._lock:
                self._procs.add(proc)
            try:
                rc: int | None = proc.wait(timeout=self.timeout)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                rc = None
            finally:
                with self._lock:
                    self._procs.discard(proc)
        return rc, log.read_text(encoding="utf-8", errors="replace")

    def kill_all(self) -> None:
        with self._lock:
            for p in self._procs:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass


def first_failure(output: str) -> str:
    m = re.search(r"^(?:FAILED|ERROR) (\S+)", output, re.M)
    return m.group(1) if m else ""


def evaluate(mutant: Mutant | None, root: Path, files: list[str], mapping: dict[str, list[str]],
             runner: Runner, mapped_only: bool, logdir: Path, keep: bool) -> Result:
    """Copy, mutate, test; the verdict of one mutant (``None``: the baseline)."""
    mid = mutant.id if mutant else "baseline"
    res = Result(mid, mutant.area if mutant else "-", mutant.equation if mutant else "", "")
    start = time.monotonic()
    work = Path(tempfile.mkdtemp(prefix=f"afo-mutant-{mid}-"))
    log = logdir / f"{mid}.log"
    log.write_text(f"# {mid}\n", encoding="utf-8")
    try:
        tree, cache = work / "repo", work / "numba_cache"
        make_copy(root, files, tree)
        cache.mkdir()
        if mutant is not None:
            err = apply(tree, mutant)
            if err:
                res.verdict, res.detail = "error", err
                return res
        else:  # the copy, not the installed tree, must be what the tests import
            probe = subprocess.run([sys.executable, "-c", "import afo_gym, agents; "
                                    "print(afo_gym.__file__); print(agents.__file__)"],
                                   cwd=tree, env=run_env(tree, cache), capture_output=True,
                                   text=True)
            paths = probe.stdout.split()
            if probe.returncode or len(paths) != 2 or not all(
                    Path(p).resolve().is_relative_to(tree.resolve()) for p in paths):
                res.verdict = "error"
                res.detail = f"the copy's packages are not the ones imported: {probe.stdout}" \
                             f"{probe.stderr[-500:]}"
                return res
        all_tests = test_files(tree)
        first = ordered_tests(mutant, mapping, all_tests)
        rest = [t for t in all_tests if t not in first]
        batches = [b for b in ([first] + ([] if mapped_only else [rest])) if b]
        if not batches:
            res.verdict, res.detail = "error", "no test files to run"
            return res
        for batch in batches:
            rc, out = runner.pytest(tree, cache, batch, log)
            res.runs.append(f"{len(batch)} files: rc={rc}")
            if rc is None:
                res.verdict, res.detail = "timeout", f"no verdict within {runner.timeout:.0f} s"
                return res
            if rc in (1, 2):  # a failing test, or a collection error the mutant caused
                res.verdict, res.killed_by = "killed", first_failure(out) or f"rc={rc}"
                return res
            if rc != 0:
                res.verdict, res.detail = "error", f"pytest exited with {rc}"
                return res
        res.verdict = "survived"
        res.detail = "mapped tests only" if mapped_only else "the whole suite passed"
        return res
    finally:
        res.seconds = time.monotonic() - start
        if keep:
            res.detail += f" (kept: {work})"
        else:
            shutil.rmtree(work, ignore_errors=True)


# ---------------------------------------------------------------------------------------------
# Reporting


def score(results: list[Result]) -> tuple[int, int, int]:
    killed = sum(r.verdict in ("killed", "timeout") for r in results)
    survived = sum(r.verdict == "survived" for r in results)
    return killed, survived, sum(r.verdict == "error" for r in results)


def summary_markdown(results: list[Result], command: str, started: str, wall: float,
                     complete: bool) -> str:
    killed, survived, errors = score(results)
    total = killed + survived
    pct = 100.0 * killed / total if total else float("nan")
    lines = [f"Mutation check of {started} (UTC), `{command}`: {killed} of {total} mutants "
             f"killed ({pct:.1f} %), {survived} survived, {errors} errors; wall time "
             f"{wall / 60:.1f} min{'' if complete else ' (INTERRUPTED: not every mutant ran)'}.",
             "", "| verdict | mutant | area | killed by / detail |", "|---|---|---|---|"]
    order = {"survived": 0, "error": 1, "timeout": 2, "killed": 3}
    for r in sorted(results, key=lambda r: (order[r.verdict], r.area, r.id)):
        lines.append(f"| {r.verdict} | `{r.id}` | {r.area} | {r.killed_by or r.detail} |")
    return "\n".join(lines) + "\n"


def print_list(mutants: list[Mutant]) -> None:
    by_area: dict[str, list[Mutant]] = {}
    for m in mutants:
        by_area.setdefault(m.area, []).append(m)
    for area, ms in by_area.items():
        print(f"{area} ({len(ms)})")
        for m in ms:
            print(f"  {m.id:42s} {', '.join(m.files):34s} {m.equation}")
    print(f"{len(mutants)} mutants in {len(by_area)} areas")


def check(root: Path, mutants: list[Mutant]) -> int:
    """Apply every mutant to a scratch copy of the files it edits; report the ones that fail."""
    bad = 0
    for m in mutants:
        with tempfile.TemporaryDirectory() as tmp:
            tree = Path(tmp)
            make_copy(root, [f for f in m.files if (root / f).is_file()], tree)
            err = apply(tree, m)
        if err:
            bad += 1
            print(f"ERROR {m.id}: {err}")
    print(f"{len(mutants) - bad} of {len(mutants)} mutants apply cleanly")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mutants", type=Path, default=DEFAULT_MUTANTS, help="the data file")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--check", action="store_true",
                    help="only check that every mutant's snippets are found exactly once")
    ap.add_argument("--only", action="append", default=[],
                    help="mutant ids or globs (repeat or comma-separate)")
    ap.add_argument("--area", action="append", default=[], help="areas or globs")
    ap.add_argument("--workers", type=int, default=1, help="mutants tested at once (default 1)")
    ap.add_argument("--mapped", action="store_true",
                    help="run only the test files mapped to the mutated files (faster; a "
                         "survivor there is not a survivor of the suite)")
    ap.add_argument("--timeout", type=float, default=None,
                    help="seconds per pytest run before the mutant counts as killed by a "
                         "timeout (default: 3 × the baseline's time, at least 900 s)")
    ap.add_argument("--nice", type=int, default=10, help="niceness of the test runs")
    ap.add_argument("--no-baseline", action="store_true",
                    help="skip the unmutated run (trust that the suite passes)")
    ap.add_argument("--out", type=Path, default=None,
                    help="results directory (default results/mutation/<time>)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary copies")
    ap.add_argument("--exclude", action="append", default=[],
                    help="leave files matching this glob (repository-relative, e.g. "
                         "'afo_gym/wrappers/*': someone's unfinished work) out of the copies")
    ap.add_argument("--min-score", type=float, default=0.0,
                    help="exit 1 if the kill ratio (%%) is below this")
    ap.add_argument("pytest_args", nargs="*", help="extra pytest arguments (after --)")
    args = ap.parse_args(argv)

    mutants, mapping = load(args.mutants)
    only = [p for o in args.only for p in o.split(",") if p]
    chosen = select(mutants, only, args.area)
    if args.list:
        print_list(chosen)
        return 0
    if args.check:
        return check(ROOT, chosen)
    if not chosen:
        print("no mutant selected")
        return 1

    started = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M")
    command = "python tools/mutation.py " + " ".join(argv if argv is not None else sys.argv[1:])
    outdir = args.out or ROOT / "results" / "mutation" / datetime.now().strftime("%Y%m%d-%H%M%S")
    logdir = outdir / "logs"
    logdir.mkdir(parents=True, exist_ok=True)
    # One snapshot of the working tree for the baseline and every mutant: edits made in the
    # tree while the check runs (it takes hours) do not leak into it.
    snapshot_dir = tempfile.TemporaryDirectory(prefix="afo-mutation-snapshot-")
    snapshot = Path(snapshot_dir.name)
    make_copy(ROOT, [f for f in tracked_files(ROOT)
                     if not any(fnmatch.fnmatchcase(f, g) for g in args.exclude)], snapshot)
    files = [str(p.relative_to(snapshot)) for p in snapshot.rglob("*") if p.is_file()]
    runner = Runner(args.nice, args.timeout or 3600.0, args.pytest_args)
    t0 = time.monotonic()
    print(f"{len(chosen)} mutants, {args.workers} worker(s), logs in {logdir}", flush=True)

    if not args.no_baseline:
        base = evaluate(None, snapshot, files, mapping, runner, False, logdir, args.keep)
        print(f"baseline: {base.verdict} in {base.seconds:.0f} s {base.detail}", flush=True)
        if base.verdict != "survived":
            print(f"the unmutated suite does not pass ({base.verdict}: "
                  f"{base.killed_by or base.detail}); see {logdir / 'baseline.log'}")
            return 2
        if args.timeout is None:
            runner.timeout = max(900.0, 3.0 * base.seconds)

    results: list[Result] = []
    lock = threading.Lock()

    def job(m: Mutant) -> Result:
        r = evaluate(m, snapshot, files, mapping, runner, args.mapped, logdir, args.keep)
        with lock:
            results.append(r)
            k, s, e = score(results)
            print(f"[{len(results)}/{len(chosen)}] {r.verdict:8s} {r.id:42s} {r.seconds:5.0f} s  "
                  f"{r.killed_by or r.detail}   (killed {k}, survived {s}, errors {e})",
                  flush=True)
        return r

    complete = False
    try:
        with ThreadPoolExecutor(max_workers=max(1, args.workers)) as pool:
            list(pool.map(job, chosen))
        complete = True
    except KeyboardInterrupt:
        runner.kill_all()
        print("interrupted", flush=True)
    finally:
        snapshot_dir.cleanup()
        wall = time.monotonic() - t0
        md = summary_markdown(results, command, started, wall, complete)
        (outdir / "summary.md").write_text(md, encoding="utf-8")
        (outdir / "summary.json").write_text(json.dumps(
            {"started_utc": started, "command": command, "wall_seconds": wall,
             "complete": complete, "results": [asdict(r) for r in results]}, indent=1,
            ensure_ascii=False), encoding="utf-8")
    killed, survived, errors = score(results)
    total = killed + survived
    pct = 100.0 * killed / total if total else 0.0
    print(f"\nkilled {killed} of {total} ({pct:.1f} %), survived {survived}, errors {errors}; "
          f"{wall / 60:.1f} min; summary in {outdir / 'summary.md'}")
    for r in results:
        if r.verdict in ("survived", "error"):
            print(f"  {r.verdict.upper():8s} {r.id}: {r.equation} {r.detail}")
    return 1 if (errors or pct < args.min_score or not complete) else 0


if __name__ == "__main__":
    sys.exit(main())
