"""Shim for a checkout: ``python scripts/benchmark.py ...`` = ``afo-gym benchmark ...``."""

from afo_gym.commands.benchmark import main

if __name__ == "__main__":
    main()
