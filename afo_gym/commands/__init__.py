"""The jobs a user runs, one module per command: ``afo-gym <command> [--help]``.

Every module here has ``main(argv: list[str] | None = None)``, ``parser()`` (its
:class:`argparse.ArgumentParser`, made with :func:`command_parser`) and a one-line module
docstring (its help line); :mod:`afo_gym.cli` finds them by name.  A command writes into
``--out`` (default ``results/<module>`` under the current directory: ``bench-envs`` writes
``results/bench_envs``), never into the
installed package.  They sit above every other layer (they may use ``agents``); nothing below
imports them.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from types import ModuleType

__all__ = ["command_parser", "load_sb3", "positive_float", "positive_int", "seed", "seed_list"]


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the module docstring's layout; appends a non-empty default to an option's help
    (not to a flag's: ``--no-x`` defaulting to True would read as the opposite)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        empty = default is None or default is False or default is argparse.SUPPRESS or (
            isinstance(default, (str, list, tuple, dict)) and not default) or action.nargs == 0
        if action.option_strings and not empty and "%(default)" not in text:
            text += " (default: %(default)s)"
        return text


def command_parser(module: str, doc: str | None, progress: bool = True
                   ) -> argparse.ArgumentParser:
    """The parser of the command module named ``module`` (its ``__name__``): ``prog``
    ``afo-gym <command>``, the module docstring as description, defaults shown in ``--help``,
    ``--out DIR`` defaulting to ``results/<module name>`` under the current directory, and (with
    ``progress``) ``--no-progress``."""
    name = module.rsplit(".", 1)[-1]
    p = argparse.ArgumentParser(prog=f"afo-gym {name.replace('_', '-')}", description=doc,
                                formatter_class=_HelpFormatter)
    p.add_argument("--out", type=Path, default=Path("results", name), metavar="DIR",
                   help="folder to write into (created if missing; a relative path is taken "
                        "from the current directory)")
    if progress:
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def positive_int(value: str) -> int:
    """An argparse ``type``: an integer >= 1 (a count, a length, a period in steps)."""
    number = int(value)
    if number < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value!r}")
    return number


def positive_float(value: str) -> float:
    """An argparse ``type``: a finite number > 0 (``nan`` and ``inf`` are refused)."""
    number = float(value)
    if not (math.isfinite(number) and number > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {value!r}")
    return number


def seed(value: str) -> int:
    """An argparse ``type``: a seed, an integer in [0, 2**32) (what NumPy, Gymnasium and
    Stable-Baselines3 take)."""
    number = int(value)
    if not 0 <= number < 2**32:
        raise argparse.ArgumentTypeError(f"a seed must be in [0, 2**32), got {value!r}")
    return number


def seed_list(value: str) -> tuple[int, ...]:
    """An argparse ``type``: comma-separated seeds (``0,1,2``), at least one, repeats
    dropped."""
    try:
        seeds = tuple(dict.fromkeys(seed(v) for v in value.split(",") if v.strip()))
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be comma-separated integers, got "
                                         f"{value!r}") from None
    if not seeds:
        raise argparse.ArgumentTypeError("seeds: give at least one")
    return seeds


def load_sb3(command: str) -> ModuleType:
    """:mod:`agents.sb3` (so Stable-Baselines3 and torch), imported on first need; without the
    ``sb3`` extra, exits with the install command for ``afo-gym <command>``."""
    try:
        import agents.sb3 as module
    except ImportError as e:
        raise SystemExit(f"afo-gym {command} needs Stable-Baselines3 and torch ({e}); install "
                         'them with: pip install "afo-gym[sb3]"') from e
    return module
