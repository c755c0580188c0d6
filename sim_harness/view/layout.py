"""The Foxglove layout for a coopnav run (``docs/foxglove-layout.json``), built with the
Foxglove SDK's layout types (``foxglove.layouts``).

Left, a 3D panel with the scene (the arena, the team in its transform tree, every
robot's scan, the headings, the contacts), fixed to the world frame and following the
payload. Right, from top to bottom: a plot of the convergence and heading errors (deg)
and the goal distance (m), from ``/team``; the state of each of the first robots over
time (State Transitions, from ``/robots``: forward or backtrack); the run's log
(contacts). ``coopnav-sim layout --out FILE`` writes it; a test keeps the file in the
project equal to what this builds.
"""

from __future__ import annotations

from pathlib import Path

import foxglove.layouts as fl

from sim_harness.episode.scene import STATIC_TOPICS, scan_topic
from sim_harness.world.team import MAX_TEAM

LAYOUT_FILE = Path(__file__).resolve().parents[2] / "docs" / "foxglove-layout.json"
SCENE_TOPICS = (*STATIC_TOPICS, "/scene/headings", "/scene/contacts")
STATE_ROBOTS = 6  # the robots whose states the layout's state panel shows


def build_layout() -> fl.Layout:
    topics: dict[str, fl.BaseRendererTopicSettings] = {
        t: fl.BaseRendererSceneUpdateTopicSettings(visible=True) for t in SCENE_TOPICS
    }
    for k in range(MAX_TEAM):
        topics[scan_topic(k)] = fl.BaseRendererLaserScanTopicSettings(
            visible=True, point_size=4.0, color_mode="flat", flat_color="#ff7f0e"
        )
    scene = fl.ThreeDeePanel(
        title="team",
        config=fl.ThreeDeeConfig(
            fixed_frame="world", follow_tf="payload", follow_mode="follow-position", topics=topics
        ),
    )
    plot = fl.PlotPanel(
        title="agreement",
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value="/team.convergence_error_deg", label="convergence error (deg)"),
                fl.PlotSeries(value="/team.heading_error_deg", label="heading error (deg)"),
                fl.PlotSeries(value="/team.goal_distance_m", label="goal distance (m)"),
            ],
            show_legend=True,
        ),
    )
    states = fl.StateTransitionsPanel(
        title="states",
        config=fl.StateTransitionsConfig(
            paths=[
                fl.StateTransitionsSeries(value=f"/robots.robots[{k}].state", label=f"robot {k}")
                for k in range(STATE_ROBOTS)
            ]
        ),
    )
    log = fl.LogPanel(title="contacts", config=fl.LogConfig(topic_to_render="/log"))
    right = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(proportion=2, content=plot),
            fl.SplitItem(proportion=2, content=states),
            fl.SplitItem(proportion=1, content=log),
        ],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=3, content=scene),
                fl.SplitItem(proportion=2, content=right),
            ],
        )
    )


def layout_json() -> str:
    """The layout as the file holds it (indented JSON)."""
    import json

    return json.dumps(json.loads(build_layout().to_json()), indent=1) + "\n"
