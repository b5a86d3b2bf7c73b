"""Shim for a checkout: ``python scripts/tune_observer.py ...`` = ``afo-gym tune ...``."""

from afo_gym.commands.tune import main

if __name__ == "__main__":
    main()
