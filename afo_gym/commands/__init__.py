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
from pathlib import Path
from types import ModuleType

__all__ = ["command_parser", "load_sb3"]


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


def load_sb3(command: str) -> ModuleType:
    """:mod:`agents.sb3` (so Stable-Baselines3 and torch), imported on first need; without the
    ``sb3`` extra, exits with the install command for ``afo-gym <command>``."""
    try:
        import agents.sb3 as module
    except ImportError as e:
        raise SystemExit(f"afo-gym {command} needs Stable-Baselines3 and torch ({e}); install "
                         'them with: pip install "afo-gym[sb3]"') from e
    return module
