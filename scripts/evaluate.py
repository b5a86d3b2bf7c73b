"""Shim for a checkout: ``python scripts/evaluate.py ...`` = ``afo-gym evaluate ...``."""

from afo_gym.commands.evaluate import main

if __name__ == "__main__":
    main()
