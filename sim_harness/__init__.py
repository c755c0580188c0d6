"""The pybullet world, experiments, metrics and plots (the ``coopnav-sim`` command)."""
