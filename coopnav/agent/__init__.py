"""The per-robot runtime: HAL + neighbour bus + controller, ticked by its HAL's clock."""

from coopnav.agent.runtime import Agent, AgentFault, TickRecord

__all__ = ["Agent", "AgentFault", "TickRecord"]
