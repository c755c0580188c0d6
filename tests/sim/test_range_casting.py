"""The analytic range sensor against pybullet's ray test, in the same world."""

from __future__ import annotations

import numpy as np
import pybullet as pb

from coopnav.hal.base import ActuatorCommand
from coopnav.hal.sim import SimSensorConfig
from sim_harness.world.physics import World


def _scans(world: World) -> np.ndarray:
    world.io._range_step = -(10**9)  # cast now
    world.io._cast(world.steps)
    return np.array([s.ranges_m for s in world.io._scans])


def test_analytic_ranges_match_pybullet_rays_including_a_pushed_obstacle(make_arena) -> None:
    arena = make_arena(
        obstacles=[(3.6, 5.0, 0.5), (2.0, 6.6, 0.4), (1.0, 3.8, 0.3), (9.0, 9.0, 0.5)],
        start=(2.0, 5.0, 10.0),
    )
    world = World(arena, 0, 3, sensors=SimSensorConfig(range_rays=36, range_fov_deg=360.0))
    try:
        # Move one obstacle as a push would (it is near the team: its new pose counts).
        pb.resetBasePositionAndOrientation(
            world.obstacle_ids[1], [1.7, 6.5, 0.25], [0, 0, 0, 1], physicsClientId=world.client
        )
        seen = disagree = 0
        for _ in range(30):
            for k in range(3):
                world.io.actuate(k, ActuatorCommand(0.2, 6.0))
            world.step()
            analytic = _scans(world)
            world.io.sensors = world.io.sensors.model_copy(update={"range_casting": "pybullet"})
            rays = _scans(world)
            world.io.sensors = world.io.sensors.model_copy(update={"range_casting": "analytic"})
            both = np.isfinite(rays) & np.isfinite(analytic)
            one = np.isfinite(rays) ^ np.isfinite(analytic)
            seen += int(both.sum())
            disagree += int(one.sum())
            hit = both
            # pybullet's cylinder is a convex hull within about a millimetre of the true
            # circle; along a grazing ray that small radial gap moves the hit point by
            # Δr / sin(grazing angle), so a few rays differ by centimetres.
            diff = np.abs(analytic[hit] - rays[hit])
            assert np.percentile(diff, 90) < 0.002
            assert np.max(diff) < 0.03
        # Only grazing rays can hit one shape and miss the other.
        assert seen > 300
        assert disagree / seen < 0.02, (disagree, seen)
    finally:
        world.close()


def test_a_sensor_inside_an_obstacle_reads_zero_and_others_are_unaffected(make_arena) -> None:
    arena = make_arena(obstacles=[(5.0, 5.0, 0.5)], start=(2.0, 5.0, 0.0))
    world = World(arena, 0, 3)
    try:
        io = world.io
        angles = np.zeros((3, 1)) + io._body_angles
        inside = [(5.1, 5.0, 0.1), (3.9, 5.0, 0.1), (1.0, 1.0, 0.1)]  # in, facing it, far
        angles[1] = np.linspace(-0.2, 0.2, angles.shape[1])  # robot 1 looks along +x
        ranges = io._cast_circles(inside, angles)
        assert np.all(ranges[0] == 0.0)
        # From 1.1 m in front of the centre of a 0.5 m circle: t = 1.1 cos a - sqrt(...)
        cos_a = np.cos(angles[1])
        expected = 1.1 * cos_a - np.sqrt(1.21 * cos_a**2 - (1.21 - 0.25))
        np.testing.assert_allclose(ranges[1], expected, atol=1e-9)
        assert np.all(np.isinf(ranges[2]))
    finally:
        world.close()
