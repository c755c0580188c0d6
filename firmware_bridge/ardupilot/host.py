"""coopnav.lua in a real Lua 5.4 interpreter, against Python stand-ins for ArduPilot's bindings.

ArduPilot runs a script's top level once, then calls the function it returns again
after the delay it returns, for as long as the script runs (the scheduler of
``libraries/AP_Scripting``). ``ScriptHost`` does the same on a ``Vehicle``'s clock:
``step()`` runs every call that is due. The bindings are the ones the script uses,
with ArduPilot's names and arguments (``libraries/AP_Scripting/docs/docs.lua``);
each call goes through ``check`` first, so a test can hold every call to that
description. ``firmware-bridge --profile ardupilot`` runs the script this way,
with the bridge's simulated Rover as the vehicle.

Needs lupa (``pip install coopnav[ardupilot]``), whose ``lupa.lua54`` is Lua 5.4, the
version ArduPilot embeds.
"""

from __future__ import annotations

import signal
import threading
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

SCRIPT = Path(__file__).with_name("coopnav.lua")
PARAM_FILE = Path(__file__).with_name("coopnav.param")
Check = Callable[[str, tuple[Any, ...]], None]
_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


class LuaMissingError(RuntimeError):
    """lupa (the Lua interpreter) is not installed."""


def lua_runtime() -> Any:
    try:
        from lupa import lua54
    except ImportError:
        raise LuaMissingError(
            "running the ArduPilot script needs lupa: pip install 'coopnav[ardupilot]'"
        ) from None
    return lua54.LuaRuntime(unpack_returned_tuples=True)


class Vehicle(Protocol):
    """What the script's bindings read and change on the autopilot."""

    def millis(self) -> float: ...
    def param_get(self, name: str) -> float | None: ...
    def param_add(self, name: str, default: float) -> None: ...
    def analog_voltage(self, pin: int) -> float | None: ...  # None: no such pin
    def send_named_float(self, name: str, value: float) -> None: ...
    def send_text(self, severity: int, text: str) -> None: ...
    def gcs_last_seen_ms(self) -> float: ...  # 0: never
    def is_armed(self) -> bool: ...
    def disarm(self) -> bool: ...
    def get_mode(self) -> int: ...
    def set_mode(self, mode: int) -> bool: ...
    def rc_override(self, channel: int, pwm: int) -> None: ...
    def rc_channels(self) -> int: ...
    def output_scaled(self, function: int) -> float: ...


_PRELUDE = """
local U = {}
U.__index = U
function U:tofloat() return self.v end
function U:toint() return math.floor(self.v) end
return function(v) return setmetatable({v = v}, U) end
"""


class ScriptHost:
    """One run of a script: ``step()`` on the vehicle's clock, ``deliver()`` for each
    MAVLink message the autopilot receives (as ``mavlink:receive_chan`` hands it over)."""

    def __init__(self, vehicle: Vehicle, script: Path = SCRIPT, check: Check | None = None) -> None:
        self.vehicle = vehicle
        self.check = check
        self.lua = lua_runtime()
        self._u32 = self.lua.execute(_PRELUDE)
        self.tables: dict[int, tuple[str, int]] = {}  # param:add_table's key → prefix, size
        self.rx_ids: set[int] = set()
        self.rx: deque[tuple[bytes, int, float]] = deque()
        self.rx_limit = 0
        self._rx_max_ids = 0
        self._install()
        returned = self.lua.execute(script.read_text(), str(script))
        self._fn, delay = self._scheduled(returned)
        self.next_ms = vehicle.millis() + delay

    # -- the scheduler -------------------------------------------------------
    @staticmethod
    def _scheduled(returned: Any) -> tuple[Any, float]:
        if not isinstance(returned, tuple) or len(returned) != 2:
            raise ValueError("a script must return its update function and a delay in ms")
        fn, delay = returned
        return fn, float(delay)

    def step(self) -> None:
        """Run the script's function if it is due by the vehicle's clock; the next call is
        the delay it returned after this one.

        SIGINT and SIGTERM wait until the call returns: raised inside a binding, their
        exception would be caught by the script's own ``pcall`` and the process would not
        stop."""
        now = self.vehicle.millis()
        if self._fn is None or now < self.next_ms:
            return
        main = threading.current_thread() is threading.main_thread()
        old = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS) if main else None
        try:
            self._fn, delay = self._scheduled(self._fn())
        finally:
            if old is not None:
                signal.pthread_sigmask(signal.SIG_SETMASK, old)
        self.next_ms = now + max(1.0, delay)

    def deliver(self, message: bytes, chan: int, t_ms: float) -> bool:
        """A message the autopilot received, queued for the script if it registered its id
        (the queue holds ``mavlink:init``'s length; beyond it messages are dropped)."""
        msgid = message_id(message)
        if msgid not in self.rx_ids:
            return False
        if len(self.rx) >= self.rx_limit:
            return False
        self.rx.append((message, chan, t_ms))
        return True

    # -- the bindings ----------------------------------------------------------
    def _bind(self, name: str, fn: Callable[..., Any], method: bool = True) -> Callable[..., Any]:
        """``fn`` as the binding ``name`` (``table:method`` or a global function): called
        from Lua with the table or object first when it is a method."""

        def call(*args: Any) -> Any:
            own = args[1:] if method else args
            if self.check is not None:
                self.check(name, own)
            return fn(*own)

        return call

    def _table(self, **methods: Callable[..., Any]) -> Any:
        t = self.lua.table()
        for k, fn in methods.items():
            t[k] = fn
        return t

    def _install(self) -> None:
        v, g, b = self.vehicle, self.lua.globals(), self._bind
        g.millis = b("millis", lambda: self._u32(v.millis()), method=False)
        g.param = self._table(
            add_table=b("param:add_table", self._add_table),
            add_param=b("param:add_param", self._add_param),
            get=b("param:get", v.param_get),
        )
        g.analog = self._table(channel=b("analog:channel", self._analog_channel))
        g.gcs = self._table(
            send_named_float=b("gcs:send_named_float", self._named_float),
            send_text=b("gcs:send_text", self._text),
            last_seen=b("gcs:last_seen", lambda: self._u32(v.gcs_last_seen_ms())),
        )
        g.mavlink = self._table(
            init=b("mavlink:init", self._mavlink_init),
            register_rx_msgid=b("mavlink:register_rx_msgid", self._register),
            receive_chan=b("mavlink:receive_chan", self._receive),
        )
        g.arming = self._table(
            is_armed=b("arming:is_armed", v.is_armed), disarm=b("arming:disarm", v.disarm)
        )
        g.vehicle = self._table(
            get_mode=b("vehicle:get_mode", v.get_mode),
            set_mode=b("vehicle:set_mode", lambda m: v.set_mode(int(m))),
        )
        g.rc = self._table(get_channel=b("rc:get_channel", self._rc_channel))
        g.SRV_Channels = self._table(
            get_output_scaled=b("SRV_Channels:get_output_scaled", lambda f: v.output_scaled(int(f)))
        )

    def _add_table(self, key: int, prefix: str, size: int) -> bool:
        if not (0 < int(key) < 200 and 0 < int(size) <= 63 and len(prefix) <= 15):
            return False
        if int(key) in self.tables:
            return False
        self.tables[int(key)] = (str(prefix), int(size))
        return True

    def _add_param(self, key: int, index: int, name: str, default: float) -> bool:
        table = self.tables.get(int(key))
        if table is None or not 1 <= int(index) <= table[1]:
            return False
        full = table[0] + str(name)
        if len(full) > 16:  # AP_MAX_NAME_SIZE
            return False
        self.vehicle.param_add(full, float(default))
        return True

    def _analog_channel(self) -> Any:
        state = {"pin": None}
        v, b = self.vehicle, self._bind

        def set_pin(pin: int) -> bool:
            if v.analog_voltage(int(pin)) is None:
                return False
            state["pin"] = int(pin)
            return True

        def voltage() -> float:
            pin = state["pin"]
            return 0.0 if pin is None else float(v.analog_voltage(pin) or 0.0)

        return self._table(
            set_pin=b("AP_HAL__AnalogSource_ud:set_pin", set_pin),
            voltage_average=b("AP_HAL__AnalogSource_ud:voltage_average", voltage),
        )

    def _rc_channel(self, chan: int) -> Any:
        n = int(chan)
        if not 1 <= n <= self.vehicle.rc_channels():
            return None
        override = self._bind(
            "RC_Channel_ud:set_override", lambda pwm: self.vehicle.rc_override(n, int(pwm))
        )
        return self._table(set_override=override)

    def _named_float(self, name: str, value: float) -> None:
        if len(name) > 10:
            raise ValueError(f"NAMED_VALUE_FLOAT name {name!r} is longer than 10 characters")
        self.vehicle.send_named_float(str(name), float(value))

    def _text(self, severity: int, text: str) -> None:
        self.vehicle.send_text(int(severity), str(text))

    def _mavlink_init(self, num_rx: int, queue: int) -> None:
        self.rx_limit = int(queue)
        self._rx_max_ids = int(num_rx)

    def _register(self, msgid: int) -> bool:
        if int(msgid) in self.rx_ids or len(self.rx_ids) >= self._rx_max_ids:
            return False
        self.rx_ids.add(int(msgid))
        return True

    def _receive(self) -> Any:
        if not self.rx:
            return None
        msg, chan, t = self.rx.popleft()
        return msg, chan, self._u32(t)


# -- mavlink_message_t, as mavlink:receive_chan hands a message to a script --------
# The 291-byte layout: checksum (2), magic, len, incompat_flags, compat_flags, seq,
# sysid, compid (1 each), msgid (3), the payload (255 + 8 for alignment is 33 × 8), the
# checksum (2) and the signature (13). Newer firmware's 298-byte layout has a 4-byte
# sysid (modules/MAVLink/mavlink_msgs.lua reads both).
def message_struct(msg: Any, wide_sysid: bool = False) -> bytes:
    """A pymavlink message as ArduPilot's C structure ``mavlink_message_t``."""
    import struct

    payload = bytes(msg.get_payload() or b"")
    h = msg.get_header()
    head = struct.pack("<HBBBBB", msg.get_crc() or 0, 0xFD, len(payload), 0, 0, h.seq)
    sysid = struct.pack("<I" if wide_sysid else "<B", h.srcSystem)
    head += sysid + bytes([h.srcComponent]) + msg.get_msgId().to_bytes(3, "little")
    body = payload.ljust(264, b"\0")
    out = head + body + b"\0" * (2 + 13)
    size = 298 if wide_sysid else 291
    return out.ljust(size, b"\0")[:size]


def message_id(struct_bytes: bytes) -> int:
    if len(struct_bytes) >= 298:
        return int.from_bytes(struct_bytes[12:15], "little")
    return int.from_bytes(struct_bytes[9:12], "little")
