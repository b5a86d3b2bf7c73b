"""Shim for a checkout: ``python scripts/soak.py ...`` = ``afo-gym soak ...``."""

from afo_gym.commands.soak import main

if __name__ == "__main__":
    main()
