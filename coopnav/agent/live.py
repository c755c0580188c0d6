"""``coopnav-agent --live``: one robot's own view, served to Foxglove as it runs.

Channels (each tick, timestamped on the robot's own clock):

- ``/robot/scan`` (``foxglove.LaserScan``, frame ``robot``): the range scan the controller
  read (evenly spaced rays; a backend whose rays are not evenly spaced, such as a few
  distance sensors, is drawn as ``/robot/rays``, lines in a ``foxglove.SceneUpdate``);
- ``/robot/tick`` (JSON): what the controller saw and decided: the nearest obstacle, the
  light's bearing, the negotiated heading, the state, the heading error, the escape state
  (``TickReport``'s fields but ``heard``);
- ``/robot/heard`` (JSON): the neighbours' messages the controller used this tick;
- ``/robot/command`` (JSON): the command the robot's backend applied.

Served by ``coopnav.live.LiveView`` (loopback unless told otherwise). Needs the Foxglove
SDK (``pip install 'coopnav[live]'``); without it ``--live`` is refused at start, naming
the extra.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from coopnav.live import LiveAddress, LiveView, require_sdk
from coopnav.transport.world_messages import TickReport

FRAME = "robot"


def _evenly_spaced(angles: np.ndarray) -> bool:
    if angles.size < 2:
        return True
    steps = np.diff(angles)
    return bool(np.allclose(steps, steps[0], rtol=1e-6, atol=1e-9))


class AgentView:
    """The live view of one agent: call ``tick(rec)`` after each of its ticks."""

    def __init__(self, robot_id: int, team: str, address: LiveAddress) -> None:
        foxglove = require_sdk()
        from foxglove.channels import LaserScanChannel, SceneUpdateChannel

        self.context = foxglove.Context()
        self.scan = LaserScanChannel("/robot/scan", context=self.context)
        self.rays = SceneUpdateChannel("/robot/rays", context=self.context)

        def channel(topic: str, title: str) -> Any:
            schema = {"type": "object", "title": f"coopnav.{title}"}
            return foxglove.Channel(topic, schema=schema, context=self.context)

        self.report = channel("/robot/tick", "RobotTick")
        self.heard = channel("/robot/heard", "RobotHeard")
        self.command = channel("/robot/command", "RobotCommand")
        self.live = LiveView(self.context, address, f"coopnav: team {team} robot {robot_id}")
        self.ticks = 0

    def tick(self, rec: Any) -> None:
        """Log one tick's view (``rec``: the agent's ``TickRecord``)."""
        from foxglove.messages import Timestamp

        frame = rec.frame
        t_s = frame.stamp_s
        ns = max(0, round(t_s * 1e9))
        sec = math.floor(t_s)
        stamp = Timestamp(max(0, sec), min(999_999_999, max(0, round((t_s - sec) * 1e9))))
        self._log_scan(frame.scan, stamp, ns)
        report = TickReport.of(rec.output, frame.light, rec.heard)
        body = report.model_dump(mode="json")
        heard = body.pop("heard")
        self.report.log({"t_s": t_s, **body}, log_time=ns)
        self.heard.log({"t_s": t_s, "heard": heard}, log_time=ns)
        self.command.log(
            {
                "t_s": t_s,
                "steering_rad": rec.sent.steering_rad,
                "drive_force_n": rec.sent.drive_force_n,
            },
            log_time=ns,
        )
        self.ticks += 1

    def _log_scan(self, scan: Any, stamp: Any, ns: int) -> None:
        from foxglove.messages import (
            Color,
            LaserScan,
            LinePrimitive,
            LinePrimitiveLineType,
            Point3,
            SceneEntity,
            SceneUpdate,
        )

        angles = np.asarray(scan.angles_rad, dtype=float)
        ranges = np.asarray(scan.ranges_m, dtype=float)
        if angles.size == 0:
            return
        if _evenly_spaced(angles):
            self.scan.log(
                LaserScan(
                    timestamp=stamp,
                    frame_id=FRAME,
                    start_angle=float(angles[0]),
                    end_angle=float(angles[-1]),
                    ranges=ranges.tolist(),
                ),
                log_time=ns,
            )
            return
        hit = np.isfinite(ranges)
        points = []
        for a, r in zip(angles[hit], ranges[hit], strict=True):
            points += [Point3(x=0.0, y=0.0, z=0.0), Point3(x=r * math.cos(a), y=r * math.sin(a))]
        line = LinePrimitive(
            type=LinePrimitiveLineType.LineList,
            thickness=0.01,
            points=points,
            color=Color(r=1.0, g=0.3, b=0.1, a=1.0),
        )
        self.rays.log(
            SceneUpdate(
                entities=[SceneEntity(timestamp=stamp, frame_id=FRAME, id="rays", lines=[line])]
            ),
            log_time=ns,
        )

    def close(self) -> None:
        self.live.stop()
