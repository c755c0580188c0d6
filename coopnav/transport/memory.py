"""In-memory bus for batch runs: range-limited, with latency and jitter (ticks) and
seeded loss.

One ``InMemoryNetwork`` per team run; each robot gets an endpoint. The harness
calls ``network.step()`` once per control tick. A message published at tick k
is deliverable from tick k + latency_ticks + j, j drawn uniformly from
0..jitter_ticks per message (a message overtaken by a newer one is never
delivered, as a receiver that takes only newer messages would drop it); each
(message, receiver) pair is lost with probability ``loss``. Draws come from
a seeded generator in publish order, so a run is reproducible. A receiver
keeps the last message it did get.

With ``rounds`` > 1 (``negotiation.rounds``) the harness steps the network once
per negotiation round, ``rounds`` times a control tick, and a latency of one tick
is the next round: a delay of d ticks is deliverable 1 + (d - 1) x rounds rounds
later (the next round, then d - 1 whole ticks).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from coopnav.transport.bus import BusConfig, BusStats, NeighbourBus, NeighbourSelector
from coopnav.transport.messages import Envelope


class InMemoryNetwork:
    def __init__(
        self,
        team: str,
        n_robots: int,
        cfg: BusConfig | None = None,
        latency_ticks: int = 1,
        loss: float = 0.0,
        seed: int = 0,
        jitter_ticks: int = 0,
        rounds: int = 1,
    ) -> None:
        if latency_ticks < 0:
            raise ValueError(f"latency_ticks must be >= 0, got {latency_ticks}")
        if jitter_ticks < 0:
            raise ValueError(f"jitter_ticks must be >= 0, got {jitter_ticks}")
        if not 0.0 <= loss < 1.0:
            raise ValueError(f"loss must be in [0, 1), got {loss}")
        if rounds < 1:
            raise ValueError(f"rounds must be >= 1, got {rounds}")
        # The network's clock counts exchanges: ``rounds`` a control tick.
        self.rounds = rounds
        self.team = team
        self.n_robots = n_robots
        self.cfg = cfg or BusConfig()
        self.latency_ticks = latency_ticks
        self.jitter_ticks = jitter_ticks
        self.loss = loss
        self._rng = np.random.default_rng(seed)
        self.tick = 0
        # Per sender: recent (tick deliverable, message, lost-for-receiver mask or None:
        # none lost), in publish order.
        self._queues: dict[int, deque[tuple[int, Envelope, list[bool] | None]]] = {}
        self._due: list[tuple[int, tuple[int, int], Envelope, list[bool] | None]] = []
        self._due_tick = -1

    def step(self) -> None:
        self.tick += 1

    def endpoint(self, robot_id: int) -> InMemoryEndpoint:
        if not 0 <= robot_id < self.n_robots:
            raise ValueError(f"robot_id {robot_id} outside 0..{self.n_robots - 1}")
        return InMemoryEndpoint(self, robot_id)

    def _publish(self, msg: Envelope) -> None:
        lost = (self._rng.random(self.n_robots) < self.loss).tolist() if self.loss > 0.0 else None
        delay = self.latency_ticks
        if self.jitter_ticks:
            delay += int(self._rng.integers(0, self.jitter_ticks + 1))
        if self.rounds > 1 and delay:
            delay = 1 + (delay - 1) * self.rounds  # the next exchange, then whole ticks
        q = self._queues.setdefault(
            msg.robot_id,
            deque(maxlen=(self.latency_ticks + self.jitter_ticks) * self.rounds + 2),
        )
        q.append((self.tick + delay, msg, lost))
        if delay == 0:
            self._due_tick = -1  # deliverable at once: the snapshot is out of date

    def due(self) -> list[tuple[int, tuple[int, int], Envelope, list[bool] | None]]:
        """Each sender's newest message deliverable now: (sender, (incarnation, seq),
        message, lost-for-receiver mask).

        Computed once per tick and shared by every receiver.
        """
        if self._due_tick != self.tick:
            now = self.tick
            snapshot = []
            for q in self._queues.values():
                for due_tick, msg, lost in reversed(q):
                    if due_tick <= now:
                        key = (msg.incarnation, msg.seq)
                        snapshot.append((msg.state.robot_id, key, msg, lost))
                        break
            self._due = snapshot
            self._due_tick = self.tick
        return self._due


class InMemoryEndpoint(NeighbourBus):
    def __init__(self, network: InMemoryNetwork, robot_id: int) -> None:
        self.network = network
        self.robot_id = robot_id
        self.stats = BusStats()
        self._selector = NeighbourSelector(robot_id, network.team, network.cfg, self.stats)
        self._seen: dict[int, tuple[int, int]] = {}

    def teammates_heard(self) -> int | None:
        return len(self._selector.latest)

    def publish(self, msg: Envelope) -> None:
        self.network._publish(msg)
        self.stats.sent += 1

    def heard(
        self,
        position_m: tuple[float, float] | None,
        now_s: float,
        centre_m: tuple[float, float] | None = None,
    ) -> list[Envelope]:
        me = self.robot_id
        seen = self._seen
        for sender, key, msg, lost in self.network.due():
            if sender == me:
                continue
            if seen.get(sender) == key:
                continue  # already taken (or already lost) this one
            seen[sender] = key
            if lost is not None and lost[me]:
                self.stats.dropped["lost"] += 1
                continue
            self._selector.offer(msg, now_s)
        return [m for _, m in self._selector.select(position_m, now_s, centre_m)]
