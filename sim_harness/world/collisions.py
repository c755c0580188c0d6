"""Where collisions are classified: each contact of the team with an obstacle is one
event from its first contact to its last, **major** if the payload or a robot's
chassis touched the obstacle or the obstacle was pushed more than
``PhysicsConfig.displaced_m`` from where it stood (also after the contact ended),
else **minor** (only wheels touched). The world (sim_harness.world.physics) finds
the contacts in pybullet each control period and reports them here."""

from __future__ import annotations

from collections.abc import Callable, Collection
from dataclasses import dataclass, field


@dataclass
class CollisionEvent:
    obstacle: int
    t_start_s: float
    t_end_s: float | None
    major: bool
    robots: set[int] = field(default_factory=set)
    payload: bool = False
    chassis: bool = False
    displaced: bool = False

    @property
    def kind(self) -> str:
        return "major" if self.major else "minor"

    def as_dict(self) -> dict[str, object]:
        return {
            "obstacle": self.obstacle,
            "t_start_s": round(self.t_start_s, 4),
            "t_end_s": None if self.t_end_s is None else round(self.t_end_s, 4),
            "kind": self.kind,
            "robots": sorted(self.robots),
            "payload": self.payload,
            "chassis": self.chassis,
            "displaced": self.displaced,
        }


class Collisions:
    """The team's collision events, as the world reports its contacts each period."""

    def __init__(self) -> None:
        self.events: list[CollisionEvent] = []
        self._open: dict[int, CollisionEvent] = {}

    def touch(
        self,
        obstacle: int,
        t_s: float,
        robots: set[int],
        payload: bool,
        chassis: bool,
        displaced: bool,
    ) -> None:
        """The team touches ``obstacle`` at ``t_s``: the robots whose links touch it, and
        whether the payload, a chassis (not a wheel) touches it and it is displaced."""
        ev = self._open.get(obstacle)
        if ev is None:
            ev = CollisionEvent(obstacle, t_s, None, False)
            self._open[obstacle] = ev
            self.events.append(ev)
        ev.robots |= robots
        ev.payload |= payload
        ev.chassis |= chassis
        ev.displaced |= displaced
        ev.major = ev.payload or ev.chassis or ev.displaced

    def settle(
        self, t_s: float, touching: Collection[int], displaced: Callable[[int], bool]
    ) -> None:
        """End the events of obstacles no longer touched at ``t_s``; an obstacle found
        ``displaced`` after its contact ended still makes its event major (it was pushed)."""
        for k in list(self._open):
            ev = self._open[k]
            if k not in touching and not ev.displaced and displaced(k):
                ev.displaced = ev.major = True
        for k in list(self._open):
            if k not in touching:
                self._open.pop(k).t_end_s = t_s

    def counts(self) -> dict[str, int]:
        major = sum(1 for e in self.events if e.major)
        return {"major": major, "minor": len(self.events) - major}
