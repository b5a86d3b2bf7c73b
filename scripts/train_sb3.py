"""Shim for a checkout: ``python scripts/train_sb3.py ...`` = ``afo-gym train ...``."""

from afo_gym.commands.train import main

if __name__ == "__main__":
    main()
