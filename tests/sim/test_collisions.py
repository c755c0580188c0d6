"""Collision classification on constructed contacts (DESIGN.md: major vs minor)."""

import math

import pybullet as pb

from coopnav.hal.base import ActuatorCommand
from sim_harness.world.physics import World


def drive_straight(arena, steps=300):
    w = World(arena, 0, 3)
    for k in range(3):
        w.io.actuate(k, ActuatorCommand(0.0, 20.0))
    for _ in range(steps):
        w.step()
    return w


def test_payload_corner_into_an_obstacle_is_major(make_arena):
    # Beside the front robot (its wheels end at y = 5.125) but in the payload's way.
    w = drive_straight(make_arena(obstacles=[(3.6, 5.55, 0.4)]))
    try:
        assert w.events, "the team never touched the obstacle"
        ev = w.events[0]
        assert ev.payload
        assert ev.major and ev.kind == "major"
        assert w.collision_counts()["major"] == 1
    finally:
        w.close()


def test_wheels_against_a_heavy_obstacle_is_minor(make_arena):
    # Head on: the front robot's sphere wheels stick out past its chassis and touch
    # first; the team cannot push 57 kg, so the obstacle is not displaced.
    w = drive_straight(make_arena(obstacles=[(3.4, 5.0, 0.6)]))
    try:
        assert w.events, "the team never touched the obstacle"
        ev = w.events[0]
        assert ev.robots == {0}
        assert not ev.payload and not ev.chassis and not ev.displaced
        assert ev.kind == "minor"
        assert w.collision_counts() == {"major": 0, "minor": 1}
    finally:
        w.close()


def test_pushing_a_light_obstacle_away_is_major(make_arena):
    w = drive_straight(make_arena(obstacles=[(3.2, 5.0, 0.2)]), steps=480)
    try:
        pos, _ = pb.getBasePositionAndOrientation(w.obstacle_ids[0], physicsClientId=w.client)
        assert math.hypot(pos[0] - 3.2, pos[1] - 5.0) > w.physics.displaced_m
        assert w.events and w.events[0].displaced and w.events[0].major
    finally:
        w.close()


def test_no_contact_no_event(make_arena):
    w = drive_straight(make_arena(obstacles=[(3.5, 7.5, 0.4)]), steps=240)
    try:
        assert w.events == []
    finally:
        w.close()


def test_an_obstacle_pushed_far_along_stays_one_collision(make_arena):
    # The contact is followed as the obstacle moves with the team, beyond where it started.
    w = drive_straight(
        make_arena(obstacles=[(3.2, 5.0, 0.2)], size=(30.0, 10.0), goal=(28.0, 5.0)), steps=1500
    )
    try:
        pos, _ = pb.getBasePositionAndOrientation(w.obstacle_ids[0], physicsClientId=w.client)
        moved = math.hypot(pos[0] - 3.2, pos[1] - 5.0)
        px, py, _ = w.payload_pose()
        touching = math.hypot(pos[0] - px, pos[1] - py) < w.layout.radius_m() + 0.2
        assert moved > 3.0
        assert touching, "the obstacle fell off the team; this test needs it pushed"
        assert len(w.events) == 1
        assert w.events[0].t_end_s is None and w.events[0].displaced
    finally:
        w.close()
