import itertools
import logging
import math
import os
import signal

import pytest

from coopnav.agent import Agent, AgentFault
from coopnav.core import ControllerConfig, Mounting, RobotController
from coopnav.hal import ActuatorCommand, Lifecycle
from coopnav.hal.fake import FakeHAL, FakeHALConfig
from coopnav.transport.memory import InMemoryNetwork


def make_agent(**cfg):
    hal = FakeHAL(FakeHALConfig(light_x_m=10.0, light_y_m=3.0, **cfg))
    net = InMemoryNetwork("t", 1)
    ctrl = RobotController(0, Mounting(0.5, 0.0, 0.5), ControllerConfig(), 0.0)
    agent = Agent(0, "t", hal, net.endpoint(0), ctrl, incarnation=1)
    agent.start()
    return agent, hal, net


def test_agent_drives_toward_the_light_on_the_hal_clock():
    agent, hal, net = make_agent()
    for _ in range(600):
        rec = agent.tick()
        net.step()
    assert rec.frame.stamp_s == pytest.approx(10.0)
    assert rec.message.t_s == rec.frame.stamp_s
    d0 = math.hypot(10.0, 3.0)
    assert math.hypot(10.0 - hal.x_m, 3.0 - hal.y_m) < d0 - 1.0
    # Heading converged on the light's bearing.
    bearing = math.atan2(3.0 - hal.y_m, 10.0 - hal.x_m)
    assert abs(math.remainder(hal.yaw_rad - bearing, 2 * math.pi)) < math.radians(10)


@pytest.mark.parametrize(
    "switch", ["lost_feedback", "failing_reads", "nan_readings", "failing_writes"]
)
def test_fault_mid_run_stops_the_robot_safely(switch):
    agent, hal, _net = make_agent()
    for _ in range(30):
        agent.tick()
    assert hal.applied[-1].drive_force_n > 0.0
    setattr(hal.faults, switch, True)
    with pytest.raises(AgentFault, match=r"robot 0.*stopped safely"):
        agent.tick()
    if switch != "failing_writes":
        assert hal.applied[-1] == ActuatorCommand.stop()
    assert hal.state is Lifecycle.INACTIVE
    # The agent stays stopped: further ticks raise the same fault.
    with pytest.raises(AgentFault):
        agent.tick()


@pytest.mark.parametrize("part", ["negotiate", "drive"])
def test_controller_exception_stops_safely(monkeypatch, part):
    agent, hal, _ = make_agent()
    agent.tick()

    def boom(*a, **k):
        raise ZeroDivisionError("bug")

    monkeypatch.setattr(agent.controller, part, boom)
    with pytest.raises(AgentFault, match="controller failed"):
        agent.tick()
    assert hal.applied[-1] == ActuatorCommand.stop()


def test_a_signal_during_the_controller_step_is_a_shutdown_not_a_fault(monkeypatch):
    # SIGTERM can land anywhere in a tick: it must reach coopnav-agent as a shutdown
    # (exit 0), not be reported as a controller failure (exit 1).
    from coopnav.process import RobotShell, Shutdown

    agent, hal, _ = make_agent()
    agent.tick()
    shell = RobotShell(0, logging.getLogger("test"), (), lambda exc: None)

    def step(*_a: object, **_k: object) -> None:
        os.kill(os.getpid(), signal.SIGTERM)  # the shell's handler raises Shutdown here

    monkeypatch.setattr(agent.controller, "negotiate", step)
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    try:
        assert shell.run(agent.tick) == 0  # an AgentFault would be exit status 1
    finally:
        signal.signal(signal.SIGINT, before[0])
        signal.signal(signal.SIGTERM, before[1])
    assert shell.status["stopped"] == "signal SIGTERM"
    assert isinstance(Shutdown("SIGTERM"), BaseException) and not issubclass(Shutdown, Exception)
    agent.close()
    assert hal.applied[-1] == ActuatorCommand.stop()


@pytest.mark.parametrize("method", ["heard", "publish"])
def test_a_failing_bus_stops_the_robot_safely(monkeypatch, method):
    agent, hal, _ = make_agent()
    for _ in range(30):
        agent.tick()
    assert hal.applied[-1].drive_force_n > 0.0

    def broken(*a, **k):
        raise ConnectionError("session closed")

    monkeypatch.setattr(agent.bus, method, broken)
    with pytest.raises(AgentFault, match="neighbour bus failed"):
        agent.tick()
    assert hal.applied[-1] == ActuatorCommand.stop()
    assert hal.state is Lifecycle.INACTIVE


def test_ids_must_agree():
    hal = FakeHAL()
    net = InMemoryNetwork("t", 2)
    ctrl = RobotController(1, Mounting(0.5, 0.0, 0.5))
    with pytest.raises(ValueError, match="robot ids differ"):
        Agent(0, "t", hal, net.endpoint(0), ctrl)


def test_two_agents_hear_each_other_through_the_bus():
    net = InMemoryNetwork("t", 2)
    agents = []
    for k in range(2):
        hal = FakeHAL(FakeHALConfig(start_y_m=float(k)))
        ctrl = RobotController(k, Mounting(0.5, 0.0, 0.5), ControllerConfig(), 0.3 * k)
        agents.append(Agent(k, "t", hal, net.endpoint(k), ctrl, incarnation=k))
        agents[-1].start()
    for _ in range(3):
        recs = [a.tick() for a in agents]
        net.step()
    assert [m.robot_id for m in recs[0].heard] == [1]
    assert [m.robot_id for m in recs[1].heard] == [0]


def test_the_loop_period_is_summarised_in_bounded_memory() -> None:
    from coopnav.agent.cli import LoopStats

    stats = LoopStats()
    t = 0.0
    for k in range(10_000):
        t += 0.050 if k % 100 == 99 else 0.0166  # 1% of the ticks late
        stats.tick(t)
    d = stats.as_dict()
    assert d["ticks"] == 10_000
    assert 16.6 <= d["period_p50_ms"] <= 16.8
    assert 16.6 <= d["period_p99_ms"] <= 50.1 and d["period_max_ms"] == 50.0
    stats.tick(t + 5.0)  # beyond the histogram: counted, and the max says how long
    assert stats.as_dict()["period_max_ms"] == 5000.0
    assert stats.counts.size == LoopStats.BINS + 1


def test_an_unpaced_loop_keeps_its_rate_when_ticks_run_late(monkeypatch) -> None:
    """The fake backend's wall-clock loop, on a virtual clock: a tick that overruns its
    period is followed by one on the grid, so the rate holds; a stall of several periods
    starts the grid again rather than ticking back to back to catch up."""
    from types import SimpleNamespace

    from coopnav.agent import cli

    clock = [0.0]
    monkeypatch.setattr(cli.time, "monotonic", lambda: clock[0])
    monkeypatch.setattr(cli.time, "sleep", lambda s: clock.__setitem__(0, clock[0] + s))
    period = 0.010
    # Most ticks take 2 ms, every 10th 14 ms (late for the next), one 35 ms (a stall).
    work = [0.035 if k == 250 else 0.014 if k % 10 == 9 else 0.002 for k in range(500)]
    starts: list[float] = []

    class Done(Exception):
        pass

    bus = SimpleNamespace(
        teammates_heard=lambda: 0, subscribed=lambda: None, stats=SimpleNamespace()
    )

    def tick():
        if len(starts) == len(work):
            raise Done
        starts.append(clock[0])
        clock[0] += work[len(starts) - 1]
        return SimpleNamespace(heard=[])

    agent = SimpleNamespace(tick=tick, bus=bus)
    robot = SimpleNamespace(after_tick=None, paced=False, period_s=period)
    with pytest.raises(Done):
        cli._loop(agent, robot, cli._Seen(), cli.LoopStats())
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    # Before the stall and after it, one tick per period on average, to the microsecond.
    assert (starts[249] - starts[0]) / 249 == pytest.approx(period, abs=1e-6)
    assert (starts[-1] - starts[251]) / (len(starts) - 252) == pytest.approx(period, abs=1e-6)
    # Only the tick right after a late one starts at once; none after that to catch up.
    assert sum(g < period / 2 for g in gaps) == 0
    assert gaps[250] == pytest.approx(0.035)  # the stall, then the grid from there
    assert gaps[251] == pytest.approx(period)


@pytest.mark.parametrize("rounds", [1, 3, 16])
def test_the_agents_rate_limit_per_teammate_grows_with_its_rounds(rounds) -> None:
    """A teammate publishes ``negotiation.rounds`` messages a period on its state key: the
    per-key rate limit an agent's bus takes is the default that many times, so a fast
    lock-step team negotiating several rounds is not rate limited."""
    from coopnav.agent.cli import _bus_config, build_parser
    from coopnav.core.config import NegotiationConfig
    from coopnav.transport.bus import BusConfig

    args = build_parser().parse_args(["--hal", "fake", "--robot", "0", "--team", "t"])
    cfg = _bus_config(args, NegotiationConfig(rounds=rounds))
    assert cfg.rate_limit_hz == BusConfig().rate_limit_hz * rounds
