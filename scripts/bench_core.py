"""Shim for a checkout: ``python scripts/bench_core.py ...`` = ``afo-gym bench-core ...``."""

from afo_gym.commands.bench_core import main

if __name__ == "__main__":
    main()
