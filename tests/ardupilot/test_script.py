"""coopnav.lua, run by a real Lua 5.4 interpreter against a stand-in rover whose bindings are
held to ArduPilot's own description of them (tests/ardupilot/bindings.py)."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
from dataclasses import dataclass, field

import pytest

from coopnav.hal.mavlink import contract as c
from firmware_bridge.ardupilot.host import SCRIPT, ScriptHost, message_struct
from tests.ardupilot.bindings import BINDINGS, GLOBALS

M = c.M
pytest.importorskip("lupa.lua54")


@dataclass
class Rover:
    """The autopilot's state the bindings read and change (a stand-in for Rover)."""

    now_ms: float = 1000.0
    params: dict[str, float] = field(
        default_factory=lambda: {"SYSID_MYGCS": 255.0, "RCMAP_THROTTLE": 3.0, "RC3_TRIM": 1500.0}
    )
    pins: dict[int, float] = field(default_factory=dict)
    armed: bool = True
    mode: int = c.ROVER_MANUAL
    last_seen_ms: float = 0.0
    overrides: list[tuple[float, int, int]] = field(default_factory=list)
    floats: list[tuple[float, str, float]] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)
    modes_set: list[int] = field(default_factory=list)
    disarms: int = 0
    servo: dict[int, float] = field(default_factory=lambda: {26: 900.0, 70: 40.0})

    def millis(self) -> float:
        return self.now_ms

    def param_get(self, name: str) -> float | None:
        return self.params.get(name)

    def param_add(self, name: str, default: float) -> None:
        self.params.setdefault(name, default)

    def analog_voltage(self, pin: int) -> float | None:
        return self.pins.get(pin)

    def send_named_float(self, name: str, value: float) -> None:
        self.floats.append((self.now_ms, name, value))

    def send_text(self, severity: int, text: str) -> None:
        self.texts.append(text)

    def gcs_last_seen_ms(self) -> float:
        return self.last_seen_ms

    def is_armed(self) -> bool:
        return self.armed

    def disarm(self) -> bool:
        self.disarms += 1
        self.armed = False
        return True

    def get_mode(self) -> int:
        return self.mode

    def set_mode(self, mode: int) -> bool:
        self.modes_set.append(mode)
        self.mode = mode
        return True

    def rc_override(self, channel: int, pwm: int) -> None:
        self.overrides.append((self.now_ms, channel, pwm))

    def rc_channels(self) -> int:
        return 16

    def output_scaled(self, function: int) -> float:
        return self.servo.get(function, 0.0)

    def named(self, name: str) -> list[tuple[float, float]]:
        return [(t, v) for t, n, v in self.floats if n == name]


class Calls:
    """Every binding the script called, each held to docs.lua's name and arguments."""

    def __init__(self) -> None:
        self.names: set[str] = set()

    def __call__(self, name: str, args: tuple) -> None:
        assert name in BINDINGS, f"{name} is not an ArduPilot binding (docs.lua)"
        want = BINDINGS[name]
        assert len(args) == len(want), f"{name}{args}: docs.lua has {name}({', '.join(want)})"
        self.names.add(name)


CALLS = Calls()  # shared by every test here: together they take the script through it all


def start(rover: Rover) -> ScriptHost:
    return ScriptHost(rover, check=CALLS)


def run(
    host: ScriptHost,
    rover: Rover,
    seconds: float,
    *,
    command_every_s: float | None = None,
    heartbeat: bool = True,
    sysid: int = 255,
    wide: bool = False,
) -> float:
    """Advance the clock in 5 ms steps, the agent's heartbeats and MANUAL_CONTROL arriving;
    when the last command arrived."""
    end = rover.now_ms + 1000 * seconds
    next_cmd = last = rover.now_ms
    while rover.now_ms < end:
        rover.now_ms += 5.0
        if heartbeat:
            rover.last_seen_ms = rover.now_ms
        if command_every_s is not None and rover.now_ms >= next_cmd:
            next_cmd = rover.now_ms + 1000 * command_every_s
            last = rover.now_ms
            msg = M.MAVLink_manual_control_message(1, 0, 0, 500, 0, 0)
            msg.pack(M.MAVLink(None, sysid, 191))
            host.deliver(message_struct(msg, wide_sysid=wide), 1, rover.now_ms)
        host.step()
    return last


def test_the_interpreter_is_lua_54_as_ardupilot_embeds():
    host = start(Rover())
    assert host.lua.eval("_VERSION") == "Lua 5.4"


def test_the_contracts_parameters_are_created_under_cn():
    rover = Rover()
    start(rover)
    for name in c.SCRIPT_PARAMS:
        assert c.script_param(name) in rover.params
    assert rover.params["CN_DEADMAN_S"] == pytest.approx(0.3)
    assert rover.params["CN_HB_LOSS_S"] == pytest.approx(1.5)
    assert all(len(n) <= 16 for n in rover.params)


@pytest.mark.parametrize("wide", [False, True])
def test_the_deadman_sets_neutral_throttle_when_commands_stop(wide):
    rover = Rover()
    host = start(rover)
    last = run(host, rover, 1.0, command_every_s=0.05, wide=wide)
    assert not rover.overrides  # commands coming: the script leaves the outputs alone
    assert rover.named("CN_WHY")[-1][1] == c.APPLIED_COMMAND
    run(host, rover, 1.0)
    first = rover.overrides[0]
    assert first[1:] == (3, 1500)  # the throttle channel at its trim
    assert 300.0 < first[0] - last <= 300.0 + 25.0  # CN_DEADMAN_S, within one 20 ms cycle
    assert {pwm for _, _, pwm in rover.overrides} == {1500}
    whys = [(t, v) for t, v in rover.named("CN_WHY") if t > last]
    assert (first[0], c.APPLIED_DEADMAN) in whys  # said at once
    assert all(v == c.APPLIED_COMMAND for t, v in whys if t < first[0])
    # commands again: the script lets them through
    n = len(rover.overrides)
    run(host, rover, 0.5, command_every_s=0.05, wide=wide)
    assert len(rover.overrides) <= n + 1
    assert rover.named("CN_WHY")[-1][1] == c.APPLIED_COMMAND


def test_manual_control_from_another_system_does_not_hold_off_the_deadman():
    rover = Rover()
    host = start(rover)
    run(host, rover, 1.0, command_every_s=0.05, sysid=77)
    assert rover.overrides and rover.named("CN_WHY")[-1][1] == c.APPLIED_DEADMAN


def test_heartbeat_loss_holds_and_disarms_and_never_arms_again():
    rover = Rover()
    host = start(rover)
    run(host, rover, 0.5, command_every_s=0.05)
    lost = rover.now_ms
    run(host, rover, 2.0, command_every_s=0.05, heartbeat=False)
    assert rover.modes_set == [c.ROVER_HOLD] and rover.disarms == 1 and not rover.armed
    whys = [(t, v) for t, v in rover.named("CN_WHY") if t > lost]
    t_fs = next(t for t, v in whys if v == c.APPLIED_FAILSAFE)
    assert 1500.0 < t_fs - lost <= 1500.0 + 25.0
    assert any("no heartbeat from GCS 255" in t for t in rover.texts)
    run(host, rover, 1.0)  # heartbeats again: disarmed, and it stays so
    assert rover.named("CN_WHY")[-1][1] == c.APPLIED_DISARMED
    assert not rover.armed and rover.modes_set == [c.ROVER_HOLD] and rover.disarms == 1


def test_before_any_heartbeat_there_is_no_failsafe():
    rover = Rover()
    host = start(rover)
    run(host, rover, 3.0, heartbeat=False)
    assert rover.disarms == 0 and rover.modes_set == []


def _diodes(rover: Rover, angles_deg: list[float], bearing_deg: float, volts: float) -> None:
    for k, a in enumerate(angles_deg):
        rover.pins[13 + k] = volts * max(0.0, math.cos(math.radians(bearing_deg - a)))


@pytest.mark.parametrize(
    ("n", "angles", "bearings"),
    [
        (4, [0, 90, 180, 270], [-170, -120, -60, -10, 0, 25, 80, 135, 179]),
        (2, [-45, 45], [-40, -20, 0, 15, 40]),
    ],
)
def test_the_light_bearing_from_two_or_four_photodiodes(n, angles, bearings):
    rover = Rover()
    rover.params |= {"CN_LGT_N": n} | {f"CN_LGT_PIN{k + 1}": 13 + k for k in range(n)}
    rover.pins = {13 + k: 0.0 for k in range(n)}
    host = start(rover)
    assert any(f"{n} light diodes" in t for t in rover.texts)
    for b in bearings:
        _diodes(rover, angles, b, 2.0)
        t0 = rover.now_ms
        run(host, rover, 0.25)
        got = [v for t, v in rover.named("LIGHT") if t > t0]
        assert got and math.degrees(got[-1]) == pytest.approx(b, abs=0.01)
    _diodes(rover, angles, 0.0, 0.01)  # dark: not seen
    t0 = rover.now_ms
    run(host, rover, 1.0)
    got = [v for t, v in rover.named("LIGHT") if t > t0]
    assert got and all(math.isnan(v) for v in got)
    assert len(got) == pytest.approx(10, abs=1)  # CN_SR_LIGHT_HZ


def test_a_light_pin_that_does_not_exist_is_said_and_no_light_is_sent():
    rover = Rover()
    rover.params |= {"CN_LGT_N": 2, "CN_LGT_PIN1": 13, "CN_LGT_PIN2": 99}
    rover.pins = {13: 1.0}
    host = start(rover)
    run(host, rover, 0.5)
    assert any("no analog pin 99" in t for t in rover.texts)
    assert rover.named("LIGHT") == []


def test_what_the_rover_applies_is_sent_from_its_servo_outputs():
    rover = Rover()
    host = start(rover)
    run(host, rover, 2.1, command_every_s=0.05)
    steer, thr = rover.named("CN_STEER"), rover.named("CN_THR")
    assert steer[-1][1] == pytest.approx(0.2) and thr[-1][1] == pytest.approx(0.4)
    assert len(thr) == pytest.approx(3, abs=1)  # 1 Hz, and once more when the reason changed


def test_a_script_error_is_said_and_the_script_goes_on():
    rover = Rover()
    host = start(rover)
    del rover.params["SYSID_MYGCS"]
    rover.params["CN_DEADMAN_S"] = None  # type: ignore[assignment]  # reads as nil: arithmetic fails
    run(host, rover, 0.1, command_every_s=0.05)
    assert any(t.startswith("coopnav: ") and "arithmetic" in t for t in rover.texts)
    rover.params["CN_DEADMAN_S"] = 0.3
    run(host, rover, 2.0, command_every_s=0.05)
    assert rover.named("CN_WHY")[-1][1] == c.APPLIED_COMMAND


def test_every_binding_the_script_calls_is_in_ardupilots_description():
    """The tests above went through every branch; each call was checked as it was made."""
    rover = Rover()
    rover.params |= {"CN_LGT_N": 4} | {f"CN_LGT_PIN{k + 1}": 13 + k for k in range(4)}
    _diodes(rover, [0, 90, 180, 270], 30.0, 2.0)
    host = start(rover)
    run(host, rover, 0.5, command_every_s=0.05)
    run(host, rover, 2.5, heartbeat=False)
    called = CALLS.names | {"uint32_t_ud:tofloat"}  # the prelude's, on millis' value
    assert called == set(BINDINGS), f"listed but never called: {set(BINDINGS) - called}"


def test_the_script_never_arms_or_selects_a_driving_mode():
    text = SCRIPT.read_text()
    assert "arming:arm" not in text and "set_output_pwm" not in text
    assert text.count("vehicle:set_mode(") == 1 and "vehicle:set_mode(MODE_HOLD)" in text


@pytest.mark.skipif(
    shutil.which("luacheck") is None and not os.environ.get("CI"),
    reason="luacheck is not installed (make setup installs it, Debian's lua-check)",
)
def test_luacheck_finds_nothing():
    p = subprocess.run(
        ["luacheck", "--no-color", "--std", "lua54", "--read-globals", *GLOBALS, "--", str(SCRIPT)],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stdout
    assert "0 warnings / 0 errors" in p.stdout
