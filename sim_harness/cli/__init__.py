"""``coopnav-sim`` and ``coopnav-negotiate``: the command line (sim_harness.cli.main)."""

from sim_harness.cli.main import console, main

__all__ = ["console", "main"]
