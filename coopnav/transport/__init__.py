"""Neighbour communication: message schema, bus interface and implementations."""
