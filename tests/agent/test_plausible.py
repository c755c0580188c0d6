"""A forged teammate on a rigid payload: what no robot on it could claim is discarded."""

from __future__ import annotations

import dataclasses

from coopnav.agent import Agent
from coopnav.agent.plausible import POSITION_TOLERANCE_M, Plausibility
from coopnav.core import ControllerConfig, Mounting, RobotController
from coopnav.core.types import MotionState, NeighbourState
from coopnav.hal.fake import FakeHAL, FakeHALConfig
from coopnav.transport.memory import InMemoryNetwork
from coopnav.transport.messages import Envelope

# A 2 m by 1 m payload; robot 0 at its leading edge.
MOUNT = Mounting(1.0, 0.0, 1.0, half_width_m=0.5)


def teammate(pos: tuple[float, float], seq: int = 1, **state: object) -> Envelope:
    st = NeighbourState(1, 0.0, None, **state)  # type: ignore[arg-type]
    return Envelope("t", 7, seq, 0.0, st, pos)


def test_positions_off_the_payload_and_endless_episodes_are_implausible() -> None:
    cfg = ControllerConfig()
    p = Plausibility(MOUNT, cfg)
    radius = (1.0**2 + 0.5**2) ** 0.5 + cfg.sensing.footprint_margin_m + POSITION_TOLERANCE_M
    assert abs(p.radius_m - radius) < 1e-12
    centre = (5.0, 5.0)
    assert p.why(teammate((4.0, 5.4)), centre) is None  # the trailing corner
    assert p.why(teammate((5.0 + radius - 0.01, 5.0)), centre) is None
    assert p.why(teammate((5.0 + radius + 0.01, 5.0)), centre) == "off the payload"
    assert p.why(teammate((40.0, 5.0)), None) is None  # no centre: nothing to check
    assert p.why(teammate((5.0, 5.0)), centre) is None
    long = cfg.backtrack.turn_reverse_s + 1.0
    back = {"state": MotionState.BACKTRACK, "backtrack_remaining_s": long}
    assert p.why(teammate((5.0, 5.0), **back), centre) == "episode longer than any"
    ok = dict(back, backtrack_remaining_s=cfg.backtrack.duration_s)
    assert p.why(teammate((5.0, 5.0), **ok), centre) is None
    # An escape episode (coopnav.core.escape) lasts no longer than escape.max_s.
    escape = {"escape_gen": 3, "escape_origin": 1, "escape_remaining_s": cfg.escape.max_s}
    assert p.why(teammate((5.0, 5.0), **escape), centre) is None
    endless = dict(escape, escape_remaining_s=cfg.escape.max_s + 60.0)
    assert p.why(teammate((5.0, 5.0), **endless), centre) == "escape episode longer than any"


def test_an_agent_discards_a_forged_teammate_and_counts_it_once() -> None:
    hal = FakeHAL(FakeHALConfig(light_x_m=10.0, light_y_m=0.0))
    net = InMemoryNetwork("t", 2)
    ctrl = RobotController(0, MOUNT, ControllerConfig(), 0.0)
    agent = Agent(0, "t", hal, net.endpoint(0), ctrl, incarnation=1)
    agent.start()
    forger = net.endpoint(1)
    heard = []
    for k in range(1, 40):
        # Robot 0 is at the payload's leading edge: the centre is 1 m behind it. The
        # forged robot 1 claims a place 2 m to the side of the centre: within radio
        # range, off the payload.
        x = hal.x_m - 1.0
        forger.publish(
            dataclasses.replace(teammate((x, hal.y_m + 2.0), seq=k // 4 + 1), t_s=k / 60.0)
        )
        net.step()
        heard.append(agent.tick().heard)
    assert all(h == () for h in heard)
    # Each forged message counted once, however many ticks it stayed the latest.
    assert agent.bus.stats.dropped["implausible"] == 39 // 4 + 1
    # The same message from a place on the payload is taken.
    forger.publish(dataclasses.replace(teammate((hal.x_m - 1.5, hal.y_m), seq=100), t_s=1.0))
    net.step()
    assert [m.robot_id for m in agent.tick().heard] == [1]


def test_the_papers_scheme_takes_teammates_as_they_come() -> None:
    from coopnav.config_files import PAPER_CONFIG, load_config

    cfg = load_config(PAPER_CONFIG)
    assert not cfg.negotiation.reject_implausible
    agent = Agent(0, "t", FakeHAL(FakeHALConfig()), InMemoryNetwork("t", 1).endpoint(0),
                  RobotController(0, MOUNT, cfg, 0.0), incarnation=1)  # fmt: skip
    assert agent.plausibility is None
