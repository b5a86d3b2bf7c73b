"""Shim for a checkout: the same as ``afo-gym learning-curves ...``."""

from afo_gym.commands.learning_curves import main

if __name__ == "__main__":
    main()
