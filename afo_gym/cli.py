"""``afo-gym <command> [options]``: the installed entry point of every job (also
``python -m afo_gym <command>``).  The commands are the modules of :mod:`afo_gym.commands`."""

from __future__ import annotations

import ast
import importlib
import importlib.util
import pkgutil
import sys

import afo_gym.commands as commands

USAGE = "usage: afo-gym <command> [options]   (afo-gym <command> --help for its options)"


def _modules() -> list[str]:
    """The command modules' names (``bench_core``; the command is ``bench-core``)."""
    return sorted(m.name for m in pkgutil.iter_modules(commands.__path__)
                  if not m.name.startswith("_"))


def available() -> dict[str, str]:
    """Command name → its one-line description (read from the source: nothing is imported,
    so the list costs no start-up and needs no optional dependency)."""
    out = {}
    for name in _modules():
        spec = importlib.util.find_spec(f"{commands.__name__}.{name}")
        source = spec.loader.get_source(spec.name) if spec and spec.loader else None
        doc = ast.get_docstring(ast.parse(source or "")) or ""
        out[name.replace("_", "-")] = (doc.strip().splitlines() or [""])[0]
    return out


def main(argv: list[str] | None = None) -> int:
    """Run ``afo-gym <command> [options]``; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        names = available()
        width = max((len(n) for n in names), default=0)
        print(USAGE)
        print("\ncommands:")
        for name, doc in names.items():
            print(f"  {name:<{width}}  {doc}")
        return 0
    if argv[0] == "--version":
        from afo_gym import __version__

        print(f"afo-gym {__version__}")
        return 0
    name = argv[0].replace("-", "_")
    if name not in _modules():
        print(f"afo-gym: unknown command {argv[0]!r}; see 'afo-gym --help'", file=sys.stderr)
        return 2
    importlib.import_module(f"{commands.__name__}.{name}").main(argv[1:])
    return 0


if __name__ == "__main__":
    sys.exit(main())
