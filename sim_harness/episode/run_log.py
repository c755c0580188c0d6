"""The record of one team run as it runs (``RunLog``): the header, one entry per control
step, the collisions, and the result computed from what was recorded. Shared by
the in-process runs and the world server, so both record a run the same way."""

from __future__ import annotations

import sys
import time
from collections.abc import Collection
from enum import StrEnum
from pathlib import Path
from typing import Any, get_args

from pydantic import BaseModel

from coopnav.hal.base import ActuatorCommand
from coopnav.live import LiveView
from coopnav.transport.world_messages import HeardWire, TickReport, TickValues
from sim_harness.episode.metrics import compute_metrics
from sim_harness.episode.record import (
    COMMAND_FIELDS,
    CONTROL_FIELDS,
    HEARD_FIELDS,
    RunRecorder,
    load_record,
)
from sim_harness.episode.scene import STATIC_TOPICS, RunScene
from sim_harness.episode.spec import RunSpec
from sim_harness.world.physics import World


def _enum_fields(model: type[BaseModel], fields: tuple[str, ...]) -> tuple[str, ...]:
    """The ``fields`` of ``model`` that hold an enum (possibly None): the record writes
    them by their value."""

    def is_enum(t: Any) -> bool:
        return (isinstance(t, type) and issubclass(t, StrEnum)) or any(
            is_enum(a) for a in get_args(t)
        )

    return tuple(f for f in fields if is_enum(model.model_fields[f].annotation))


_CONTROL_ENUMS = _enum_fields(TickReport, CONTROL_FIELDS)
_HEARD_ENUMS = _enum_fields(HeardWire, HEARD_FIELDS)
_NO_CONTROL = dict.fromkeys(CONTROL_FIELDS + COMMAND_FIELDS)


def _values(row: dict[str, Any], obj: Any, fields: tuple[str, ...], enums: tuple[str, ...]) -> None:
    """``obj``'s ``fields`` into ``row``, the ``enums`` among them by their value."""
    for f in fields:
        row[f] = getattr(obj, f)
    for f in enums:
        if (v := row[f]) is not None:
            row[f] = v.value


def _robot_row(
    world: World,
    k: int,
    failed: bool,
    report: TickValues | None,
    sent: ActuatorCommand | None,
) -> dict[str, Any]:
    """Robot ``k``'s row of /robots: its pose (the world's), then what its controller saw
    and did this tick (all None without a report); the fields are the record's schema."""
    x, y, yaw = world.io.poses[k]
    vx, vy = world.robot_velocity(k)
    row: dict[str, Any] = {
        "id": k,
        "failed": failed,
        "x_m": x,
        "y_m": y,
        "yaw_rad": yaw,
        "vx_mps": vx,
        "vy_mps": vy,
    }
    if report is None or sent is None:
        row.update(_NO_CONTROL)
        return row
    _values(row, report, CONTROL_FIELDS, _CONTROL_ENUMS)
    row["steering_rad"] = sent.steering_rad
    row["drive_force_n"] = sent.drive_force_n
    return row


def _heard_rows(k: int, report: TickValues) -> list[dict[str, Any]]:
    rows = []
    for h in report.heard:
        row: dict[str, Any] = {"receiver": k}
        _values(row, h, HEARD_FIELDS, _HEARD_ENUMS)
        rows.append(row)
    return rows


class RunLog:
    """The record of one team run: the header, one entry per control step, the result.

    Shared by the batch harness and the world server, so both record a run
    the same way and compute the same result from it.
    """

    def __init__(
        self, spec: RunSpec, world: World, failed: list[int], max_time_s: float, out_dir: Path
    ) -> None:
        self.spec = spec
        self.world = world
        self.failed = failed
        self.max_time_s = max_time_s
        self.out_dir = out_dir
        self.path = out_dir / "record.mcap"
        self.rec = RunRecorder(self.path, keep=True)
        self.scene: RunScene | None = None
        self.live: LiveView | None = None
        self.waited_s = 0.0  # spent waiting for a live client (spec.live_wait_s)
        self._n_closed = 0
        # Wall time of the control loop's parts besides the world's own (World.wall_s):
        # the robots' ticks (timed by the loop) and recording (timed here).
        self.wall_s = {"agents": 0.0, "record": 0.0}
        arena = spec.arena
        self.rec.write(
            "/run",
            0.0,
            {
                "arena": arena.model_dump(mode="json"),
                "goal_index": spec.goal_index,
                "robots": spec.robots,
                "failed": failed,
                "seed": spec.seed,
                "config": spec.config.model_dump(mode="json"),
                "layout": {
                    "payload_length_m": world.layout.payload_length_m,
                    "payload_width_m": world.layout.payload_width_m,
                    "mounts": [[p.mounting.x_m, p.mounting.y_m] for p in world.layout.places],
                },
                "control_hz": spec.physics.control_hz,
                # The world's own settings: enough to rebuild it (sim_harness.episode.replay).
                "physics": spec.physics.model_dump(mode="json"),
                "sensors": spec.sensors.model_dump(mode="json"),
                "drive": spec.drive.model_dump(mode="json"),
                "max_time_s": max_time_s,
            },
        )
        try:
            if spec.scene or spec.live is not None:
                self.scene = RunScene(self.rec.context, world, failed)
            if spec.live is not None:
                self._serve(spec)
        except BaseException:
            self.rec.close()  # the file is finished whatever went wrong
            raise

    def _serve(self, spec: RunSpec) -> None:
        """The live view on the record's context, and waiting for a client if asked."""
        assert spec.live is not None
        self.live = LiveView(
            self.rec.context, spec.live, f"coopnav: {spec.arena.name}", self._subscribed
        )
        print(self.live.announce(), file=sys.stderr, flush=True)
        if spec.live_wait_s > 0:
            t0 = time.perf_counter()
            if not self.live.wait_for_client(spec.live_wait_s):
                print(
                    f"live view: no client within {spec.live_wait_s:g} s; running anyway",
                    file=sys.stderr,
                    flush=True,
                )
            self.waited_s = time.perf_counter() - t0

    def _subscribed(self, topic: str) -> None:
        """A live client subscribed: the scene logged once goes again, for it."""
        if self.scene is not None and topic in STATIC_TOPICS:
            self.scene.resend = True

    def step(
        self,
        reports: dict[int, tuple[TickValues, ActuatorCommand]],
        dead: Collection[int],
    ) -> float:
        """Record the current step (before physics advances); returns the goal distance."""
        t0 = time.perf_counter()
        world, rec = self.world, self.rec
        t = world.t_s
        x, y, yaw = world.payload_pose()
        vx, vy = world.payload_velocity()
        gd = world.distance_to_goal(x, y)
        payload = {
            "t_s": t,
            "x_m": x,
            "y_m": y,
            "yaw_rad": yaw,
            "vx_mps": vx,
            "vy_mps": vy,
            "goal_distance_m": gd,
        }
        rec.write("/payload", t, payload)
        rows = []
        for k in range(self.spec.robots):
            rs = reports.get(k)
            rows.append(
                _robot_row(world, k, k in dead, rs[0] if rs else None, rs[1] if rs else None)
            )
        rec.write("/robots", t, {"t_s": t, "robots": rows})
        if self.scene is not None:
            self.scene.step(t, (x, y, yaw), gd, payload, rows, dead)
        rec.write(
            "/neighbours",
            t,
            {
                "t_s": t,
                "heard": [h for k, (rep, _) in reports.items() for h in _heard_rows(k, rep)],
            },
        )
        self.wall_s["record"] += time.perf_counter() - t0
        return gd

    def closed_collisions(self) -> None:
        """Record the collisions that have ended since the last call."""
        events = self.world.events
        while self._n_closed < len(events) and events[self._n_closed].t_end_s is not None:
            t0 = time.perf_counter()
            ev = events[self._n_closed]
            self.rec.write("/collisions", ev.t_end_s or 0.0, ev.as_dict())
            self._n_closed += 1
            self.wall_s["record"] += time.perf_counter() - t0

    def finish(self, reached: bool, wall_s: float, faults: list[str], **extra: Any) -> None:
        world = self.world
        for ev in world.events[self._n_closed :]:
            self.rec.write("/collisions", world.t_s, ev.as_dict())
        self._n_closed = len(world.events)
        self.rec.write(
            "/result",
            world.t_s,
            {"wall_time_s": wall_s, "faults": faults, "reached": reached, **extra},
        )

    def close(self) -> None:
        try:
            self.rec.close()
        finally:
            if self.live is not None:
                self.live.stop()

    def result(
        self, wall0: float, faults: list[str], write_files: bool, **extra: Any
    ) -> dict[str, Any]:
        """Metrics from the record, with the run's identity; writes result.json and the plot."""
        spec, world = self.spec, self.world
        # The messages as written to the record (tests check that reading the file
        # back gives the same metrics).
        record = self.rec.kept if self.rec.kept is not None else load_record(self.path)
        result = compute_metrics(record)
        wall = time.perf_counter() - wall0
        parts = {**self.wall_s, **world.wall_s}
        parts = {k: round(parts[k], 4) for k in ("agents", "physics", "collisions", "record")}
        parts["other"] = round(max(0.0, wall - sum(parts.values())), 4)
        result.update(
            {
                "wall_time_s": wall,
                "wall_breakdown_s": parts,
                "sim_time_s": world.t_s,
                "arena": spec.arena.name,
                "goal": spec.goal_index,
                "seed": spec.seed,
                "failed_at_start_ids": self.failed,
                "distance_m": spec.arena.distance_to_goal(spec.goal_index),
                "max_time_s": self.max_time_s,
                "negotiation": spec.config.negotiation.scheme,
                "faults": faults,
                "rtf": round(world.t_s / max(1e-9, wall), 2),
                **extra,
            }
        )
        if write_files:
            import json

            (self.out_dir / "result.json").write_text(json.dumps(result, indent=2))
            if spec.plot:
                from sim_harness.episode.plot import plot_trajectory

                plot_trajectory(record, self.out_dir / "trajectory.png", result)
        return result
