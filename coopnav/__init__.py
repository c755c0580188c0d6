"""coopnav: negotiation-based obstacle avoidance for teams carrying one object together."""

__version__ = "0.1.0"
