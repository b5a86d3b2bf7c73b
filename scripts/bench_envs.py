"""Shim for a checkout: ``python scripts/bench_envs.py ...`` = ``afo-gym bench-envs ...``."""

from afo_gym.commands.bench_envs import main

if __name__ == "__main__":
    main()
