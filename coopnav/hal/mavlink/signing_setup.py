"""``coopnav-signing-setup``: install the agent's MAVLink 2 signing key on a robot.

    coopnav-signing-setup --device CONN --signing-key FILE [--baud B] [--new]
                          [--passphrase TEXT] [--old-key FILE] [--robot-sysid N]

Sends SETUP_SIGNING with the 32 bytes the agent signs with (``--signing-key``, 64 hex
digits, as ``coopnav-agent --signing-key`` reads it), then checks that the robot's
packets verify with it. ``--new`` first writes a fresh random key to the file.
``--passphrase`` derives the key as MAVProxy's ``signing setup PASSPHRASE`` does, the
SHA-256 of the passphrase (MAVProxy's mavproxy_signing.py), and writes it to the file,
so an agent and a robot set up with MAVProxy agree. ``--old-key``: the robot already
signs with that key (SETUP_SIGNING must then be signed with it).

ArduPilot stores the key and signs from then on (libraries/GCS_MAVLink/GCS_Signing.cpp,
handle_setup_signing); so does ``firmware-bridge --profile ardupilot``. Exit status 0
when the robot signs with the key, 1 when it does not, 2 for bad options.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time
from pathlib import Path
from typing import Any

from coopnav.hal.mavlink import contract as c

M = c.M


def key_from_passphrase(passphrase: str) -> bytes:
    """The key MAVProxy's ``signing setup PASSPHRASE`` installs: SHA-256 of the text."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def write_key(path: Path, key: bytes) -> None:
    path.write_text(key.hex() + "\n")
    path.chmod(0o600)


def wait_rover(conn: Any, sysid: int | None, timeout_s: float) -> int | None:
    """The system id of the first ground rover (or of rover ``sysid``) whose heartbeat
    arrives within ``timeout_s``, sending ours meanwhile; None when none does."""
    end = time.monotonic() + timeout_s
    next_hb = 0.0
    while time.monotonic() < end:
        if time.monotonic() >= next_hb:
            next_hb = time.monotonic() + 0.5
            conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.1)
        if msg is None or msg.type != M.MAV_TYPE_GROUND_ROVER:
            continue
        if sysid is None or msg.get_srcSystem() == sysid:
            return msg.get_srcSystem()
    return None


def setup(
    device: str,
    key: bytes,
    *,
    baud: int = 57600,
    old_key: bytes | None = None,
    robot_sysid: int | None = None,
    sysid: int = c.DEFAULT_CONTROLLER_SYSID,
    timeout_s: float = 10.0,
) -> tuple[bool, str]:
    """Install ``key`` on the robot at ``device``; (it now signs with it, what happened)."""
    where = c.describe(device)
    conn = c.open_connection(
        device, baud=baud, source_system=sysid, source_component=c.AGENT_COMPONENT
    )
    try:
        if old_key is not None:
            c.harden_signing(conn, old_key, c.SigningCounters())
        target = wait_rover(conn, robot_sysid, timeout_s)
        if target is None:
            return False, f"{where}: no heartbeat from a ground rover within {timeout_s:g} s"
        stamp = c.signing_now()
        for _ in range(3):  # SETUP_SIGNING has no answer: send it a few times
            conn.mav.send(
                M.MAVLink_setup_signing_message(target, c.ROBOT_COMPONENT, list(key), stamp)
            )
            time.sleep(0.1)
    finally:
        conn.close()
    time.sleep(0.3)
    conn = c.open_connection(
        device, baud=baud, source_system=sysid, source_component=c.AGENT_COMPONENT
    )
    try:
        counters = c.SigningCounters()
        c.harden_signing(conn, key, counters)
        ok = wait_rover(conn, target, 5.0) is not None
    finally:
        conn.close()
    if ok:
        return True, f"robot system {target} signs with the key (id {key[:4].hex()}…)"
    return False, (
        f"{where}: robot system {target} does not sign with the new key ({counters.unsigned} "
        f"unsigned, {counters.forged} with another key): if it already signed, give that key "
        "with --old-key; some ArduPilot releases take SETUP_SIGNING only over USB"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="coopnav-signing-setup", description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", required=True, help="the robot's link: serial port, udpout:...")
    ap.add_argument("--baud", type=int, default=57600)
    ap.add_argument("--signing-key", type=Path, required=True, help="the agent's key file")
    ap.add_argument("--new", action="store_true", help="write a fresh random key to the file first")
    ap.add_argument("--passphrase", help="derive the key as MAVProxy's 'signing setup' does")
    ap.add_argument("--old-key", type=Path, help="the key the robot signs with now, if any")
    ap.add_argument(
        "--robot-sysid", type=int, help="the robot's system id (default: the first rover)"
    )
    ap.add_argument("--sysid", type=int, default=c.DEFAULT_CONTROLLER_SYSID, help="ours (255)")
    ap.add_argument(
        "--timeout-s", type=float, default=10.0, help="wait this long for the robot (10)"
    )
    args = ap.parse_args(argv)
    try:
        if args.new and args.passphrase:
            raise c.SigningKeyError("--new and --passphrase: give one of them")
        if args.new:
            write_key(args.signing_key, os.urandom(32))
        elif args.passphrase is not None:
            write_key(args.signing_key, key_from_passphrase(args.passphrase))
        key = c.read_signing_key(args.signing_key)
        old = c.read_signing_key(args.old_key) if args.old_key else None
        ok, what = setup(
            args.device,
            key,
            baud=args.baud,
            old_key=old,
            robot_sysid=args.robot_sysid,
            sysid=args.sysid,
            timeout_s=args.timeout_s,
        )
    except (c.SigningKeyError, c.NoSuchDeviceError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(what if ok else f"error: {what}", file=sys.stdout if ok else sys.stderr)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
