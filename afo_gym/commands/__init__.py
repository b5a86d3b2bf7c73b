"""The jobs a user runs, one module per command: ``afo-gym <command> [--help]``.

Every module here has ``main(argv: list[str] | None = None)`` and a one-line module
docstring (its help line); :mod:`afo_gym.cli` finds them by name.  They sit above every
other layer (they may use ``agents``); nothing below imports them.
"""
