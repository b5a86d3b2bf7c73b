"""Shim for a checkout: ``python scripts/wrapped.py ...`` = ``afo-gym wrapped ...``."""

from afo_gym.commands.wrapped import main

if __name__ == "__main__":
    main()
