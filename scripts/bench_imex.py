"""Shim for a checkout: ``python scripts/bench_imex.py ...`` = ``afo-gym bench-imex ...``."""

from afo_gym.commands.bench_imex import main

if __name__ == "__main__":
    main()
