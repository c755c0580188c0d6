"""The link: its errors, the connection strings (serial, UDP, TCP, a log), opening
a connection, reading and writing packets in batches, and the link's counters."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from coopnav.core.model import ConfigError
from coopnav.hal.base import HalError
from coopnav.hal.mavlink.contract.signing import SigningCounters


# -- connections --------------------------------------------------------------
class MavlinkError(HalError):
    """Base of the MAVLink link's errors."""


class NoSuchDeviceError(MavlinkError, ConfigError):
    """The connection string names a port or file that does not exist or cannot open (a
    user error: the commands exit 2 naming the device)."""


class NoHeartbeatError(MavlinkError):
    """Nothing answered with a heartbeat within the timeout."""


class SignatureRejectedError(MavlinkError):
    """Packets arrive, but their MAVLink 2 signature does not verify with our key."""


class WrongVehicleError(MavlinkError):
    """The other end's heartbeat is not the vehicle type this contract expects."""


def describe(device: str) -> str:
    if device.startswith(("udpin:", "udpout:", "udp:", "tcp:", "tcpin:")):
        return device
    if device.endswith((".tlog", ".mavlink")):
        return f"recorded log {device}"
    return f"serial port {device}"


def is_log(device: str) -> bool:
    return device.endswith((".tlog", ".mavlink"))


def is_serial(device: str) -> bool:
    return not is_log(device) and ":" not in device.split("/")[0]


def open_connection(
    device: str,
    *,
    baud: int = 57600,
    source_system: int,
    source_component: int,
) -> Any:
    """A pymavlink connection for ``device``: a serial port (with ``baud``),
    ``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``tcp:HOST:PORT`` or a recorded
    ``.tlog``. Raises ``NoSuchDeviceError`` naming the device."""
    if is_log(device) and not Path(device).is_file():
        raise NoSuchDeviceError(f"{describe(device)}: no such file")
    if is_serial(device) and not Path(device).exists():
        raise NoSuchDeviceError(f"{describe(device)}: no such port")
    try:
        conn = mavutil.mavlink_connection(
            device,
            baud=baud,
            source_system=source_system,
            source_component=source_component,
            dialect="common",
            autoreconnect=False,
            retries=0,
        )
    except (OSError, ValueError) as exc:
        raise NoSuchDeviceError(f"{describe(device)}: cannot open: {exc}") from exc
    except Exception as exc:  # pyserial's SerialException is an OSError; others are not
        raise NoSuchDeviceError(f"{describe(device)}: cannot open: {exc}") from exc
    return conn


def read_packets(conn: Any) -> list[Any]:
    """Every packet that has arrived, without waiting: the bytes read as they are and
    parsed by pymavlink's parser (``mav.parse_buffer``), without ``mavutil``'s per-message
    bookkeeping, which costs as much as decoding here. A packet split across reads is
    completed by the next read."""
    data = conn.recv(4096)
    if not data:
        return conn.mav.parse_buffer(b"") or []
    return conn.mav.parse_buffer(data) or []


def pack_batch(conn: Any, msgs: Sequence[Any]) -> bytes:
    """``msgs`` packed in order for one write (one datagram on UDP, one write on a serial
    port), counted as ``mav.send`` counts each. A receiver parses them one by one as if
    they had come apart (MAVLink is a byte stream)."""
    mav = conn.mav
    parts = []
    for msg in msgs:
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        mav.total_packets_sent += 1
        mav.total_bytes_sent += len(buf)
        parts.append(buf)
    return b"".join(parts)


# -- counters -----------------------------------------------------------------
def link_counters(conn: Any, dropped: Counter[str], signing: SigningCounters | None) -> dict:
    mav = conn.mav
    out: dict[str, Any] = {
        "packets_sent": mav.total_packets_sent,
        "bytes_sent": mav.total_bytes_sent,
        "packets_received": mav.total_packets_received,
        "bytes_received": mav.total_bytes_received,
        "receive_errors": mav.total_receive_errors,
        "dropped": dict(dropped),
    }
    if signing is not None:
        out["signing"] = signing.as_dict()
    return out
