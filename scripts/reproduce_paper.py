"""Shim for a checkout: ``python scripts/reproduce_paper.py ...`` = ``afo-gym reproduce ...``."""

from afo_gym.commands.reproduce import main

if __name__ == "__main__":
    main()
