"""The command line's user error, shared by its modules (``python -m sim_harness.cli``
runs cli.py as ``__main__``: a class defined there would be a second class)."""


class UserError(Exception):
    """Reported as ``error: ...`` without a traceback, exit status 2."""
