"""``afo-gym <command> [options]``: the installed entry point of every job (also
``python -m afo_gym <command>``).  The commands are the modules of :mod:`afo_gym.commands`."""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil
import sys

import afo_gym.commands as commands


def available() -> dict[str, str]:
    """Command name → its one-line description."""
    out = {}
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        out[info.name.replace("_", "-")] = (module.__doc__ or "").strip().splitlines()[0]
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        names = available()
        width = max((len(n) for n in names), default=0)
        print("usage: afo-gym <command> [options]   (afo-gym <command> --help for its options)")
        print("\ncommands:")
        for name, doc in names.items():
            print(f"  {name:<{width}}  {doc}")
        return 0
    name = argv[0].replace("-", "_")
    if name.startswith("_") or importlib.util.find_spec(
            f"{commands.__name__}.{name}") is None:
        print(f"afo-gym: unknown command {argv[0]!r}; see 'afo-gym --help'", file=sys.stderr)
        return 2
    module = importlib.import_module(f"{commands.__name__}.{name}")
    module.main(argv[1:])
    return 0


if __name__ == "__main__":
    sys.exit(main())
