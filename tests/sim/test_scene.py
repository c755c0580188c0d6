"""The record's Foxglove scene, read back from the MCAP file with Foxglove's protobuf
schemas (real pybullet runs)."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from coopnav.hal.base import ActuatorCommand
from sim_harness.episode.record import SCHEMAS, load_record, read_scene
from sim_harness.episode.replay import replay
from sim_harness.episode.run import run_team
from sim_harness.episode.run_log import RunLog
from sim_harness.episode.scene_shapes import relative_pose
from sim_harness.episode.spec import RunSpec
from sim_harness.view.layout import LAYOUT_FILE, SCENE_TOPICS, layout_json
from sim_harness.world.physics import World
from tests.sim.conftest import arena


def scene_of(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, object]]]]:
    """(schema name by topic, (log time, decoded message) by topic) of a record."""
    schemas: dict[str, str] = {}
    out: dict[str, list[tuple[int, object]]] = defaultdict(list)
    for topic, schema, ns, msg in read_scene(path):
        schemas[topic] = schema
        out[topic].append((ns, msg))
    return schemas, out


@pytest.fixture(scope="module")
def scene_run(tmp_path_factory):
    """Four robots round an obstacle, robot 2 failed: the run's result and its record."""
    out = tmp_path_factory.mktemp("scene")
    a = arena(obstacles=[(7.0, 5.2, 0.6)], goal=(12.0, 5.0))
    result = run_team(
        RunSpec(arena=a, robots=4, fail=[2], max_time_s=12.0, plot=False, out_dir=out)
    )
    return a, result, out / "record.mcap"


def test_the_scene_uses_foxglove_schemas_and_the_robots_poses_are_the_worlds(scene_run):
    a, _result, path = scene_run
    schemas, msgs = scene_of(path)
    assert schemas["/scene/arena"] == "foxglove.SceneUpdate"
    assert schemas["/scene/team"] == "foxglove.SceneUpdate"
    assert schemas["/scene/headings"] == "foxglove.SceneUpdate"
    assert schemas["/tf"] == "foxglove.FrameTransforms"
    assert all(schemas[f"/robots/{k}/scan"] == "foxglove.LaserScan" for k in range(4))
    # the data channels keep their names
    assert schemas["/robots"] == "coopnav.Robots" and schemas["/payload"] == "coopnav.Payload"

    (_, arena_update), *_ = msgs["/scene/arena"]
    obstacles = next(e for e in arena_update.entities if e.id == "obstacles")
    assert len(obstacles.cylinders) == len(a.obstacles)
    assert obstacles.cylinders[0].pose.position.x == pytest.approx(7.0)
    assert obstacles.cylinders[0].size.x == pytest.approx(1.2)

    robots = {round(m["t_s"] * 1e9): m["robots"] for _, m in msgs["/robots"]}
    payload = {round(m["t_s"] * 1e9): m for _, m in msgs["/payload"]}
    assert len(msgs["/tf"]) > 100
    for ns, tfs in msgs["/tf"]:
        frames = {t.child_frame_id: t for t in tfs.transforms}
        assert {"payload", "robot_3", "robot_3/wheel_left", "robot_3/wheel_right"} <= set(frames)
        p = frames["payload"]
        assert p.parent_frame_id == "world"
        assert p.timestamp.seconds * 10**9 + p.timestamp.nanos == ns
        pay = payload[ns]
        assert (p.translation.x, p.translation.y) == (pay["x_m"], pay["y_m"])
        yaw = 2 * math.atan2(p.rotation.z, p.rotation.w)
        assert math.remainder(yaw - pay["yaw_rad"], math.tau) == pytest.approx(0.0, abs=1e-9)
        for row in robots[ns]:
            t = frames[f"robot_{row['id']}"]
            assert t.parent_frame_id == "payload"
            want = relative_pose(
                (pay["x_m"], pay["y_m"], pay["yaw_rad"]), (row["x_m"], row["y_m"], row["yaw_rad"])
            )
            assert t.translation.x == pytest.approx(want[0], abs=1e-12)
            assert t.translation.y == pytest.approx(want[1], abs=1e-12)
            wheel = frames[f"robot_{row['id']}/wheel_left"]
            steer = 2 * math.atan2(wheel.rotation.z, wheel.rotation.w)
            assert steer == pytest.approx(row["steering_rad"] or 0.0, abs=1e-12)

    scans = msgs["/robots/0/scan"]
    assert len(scans) > 100
    _, scan = scans[len(scans) // 2]
    assert scan.frame_id == "robot_0" and len(scan.ranges) == 24
    assert scan.end_angle - scan.start_angle == pytest.approx(math.radians(270))
    assert any(math.isfinite(r) for _, s in scans for r in s.ranges), "no scan saw the obstacle"

    # The failed robot is drawn in another colour than the live ones.
    (_, team), *_ = msgs["/scene/team"]
    body = {e.id: e.cubes[0].color for e in team.entities if e.cubes and e.id != "payload"}
    assert body["robot_2"].r > 0.5 and body["robot_0"].r < 0.5
    assert body["robot_0"] == body["robot_1"] == body["robot_3"]

    # The team's telemetry, for plots.
    team_rows = [m for _, m in msgs["/team"]]
    assert team_rows and all(r["failed"] == 1 for r in team_rows)
    assert any(r["convergence_error_deg"] is not None for r in team_rows)


def test_a_new_record_replays_exactly_and_an_old_format_one_too(scene_run, tmp_path):
    _a, _result, path = scene_run
    rec = load_record(path)
    res = replay(rec)
    assert res.reproduced and res.max_deviation_m == 0.0
    # A record as coopnav wrote them before the scene: mcap's own writer, only the data
    # channels. It reads and replays the same.
    old = tmp_path / "old.mcap"
    with old.open("wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="coopnav")
        ids = {}
        for topic, schema in SCHEMAS.items():
            sid = w.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
            ids[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        with path.open("rb") as src:
            for _s, ch, m in make_reader(src).iter_messages(log_time_order=False):
                if ch.topic in ids:
                    w.add_message(ids[ch.topic], m.log_time, m.data, m.publish_time)
        w.finish()
    old_rec = load_record(old)
    assert old_rec == rec
    assert replay(old_rec).max_deviation_m == 0.0


def test_a_contact_is_marked_while_it_lasts_and_logged(tmp_path):
    # Head on into a heavy obstacle, then back off: one minor contact that begins and ends.
    a = arena(obstacles=[(3.4, 5.0, 0.6)])
    spec = RunSpec(arena=a, robots=3, plot=False)
    world = World(a, 0, 3)
    log = RunLog(spec, world, [], 60.0, tmp_path)
    try:
        for drive, steps in ((20.0, 300), (-20.0, 240)):
            for k in range(3):
                world.io.actuate(k, ActuatorCommand(0.0, drive))
            for _ in range(steps):
                world.io.sense(0)
                log.step({}, set())
                world.step()
                log.closed_collisions()
        assert world.events and world.events[0].t_end_s is not None, "no contact began and ended"
        log.finish(False, 1.0, [])
    finally:
        log.close()
        world.close()
    schemas, msgs = scene_of(tmp_path / "record.mcap")
    # Every channel the project's Foxglove layout shows is one the record has.
    assert set(SCENE_TOPICS) | {"/team", "/log", "/robots/0/scan", "/robots"} <= set(schemas)
    updates = [u for _, u in msgs["/scene/contacts"]]
    assert [e.id for e in updates[0].entities] == ["contact-0"]
    assert [d.id for d in updates[1].deletions] == ["contact-0"]
    lines = [m.message for _, m in msgs["/log"]]
    assert lines[0].startswith("contact 0 began: robot 0 touched obstacle 0")
    assert lines[1].startswith("contact 0 ended: minor collision with obstacle 0")
    began, ended = (t for t, _ in msgs["/log"][:2])
    assert began / 1e9 == pytest.approx(world.events[0].t_start_s, abs=0.02)
    assert ended / 1e9 == pytest.approx(world.events[0].t_end_s, abs=0.02)


def test_the_layout_file_is_the_one_the_project_builds():
    assert LAYOUT_FILE.read_text() == layout_json()
    layout = json.loads(LAYOUT_FILE.read_text())
    panels = json.dumps(layout)
    for path in ("/team.convergence_error_deg", "/robots.robots[0].state", "/scene/arena"):
        assert path in panels
