"""``python -m firmware_bridge.conformance``: run the suite against an endpoint."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import firmware_bridge.conformance as package
from coopnav.hal.mavlink import contract as c
from firmware_bridge.conformance.checks import Suite
from firmware_bridge.conformance.link import UNJUDGED, Check


def table(checks: list[Check]) -> str:
    width = max(len(ch.name) for ch in checks)
    rows = [f"{'check':<{width}}  result    detail", f"{'-' * width}  --------  ------"]
    for ch in checks:
        verdict = (
            "skip"
            if ch.passed is None
            else "UNJUDGED"
            if ch.passed == UNJUDGED
            else ("PASS" if ch.passed else "FAIL")
        )
        rows.append(f"{ch.name:<{width}}  {verdict:<8}  {ch.detail}")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m firmware_bridge.conformance",
        description=(package.__doc__ or "").split("\n\n")[0],
    )
    ap.add_argument("--device", required=True, help="serial port, udpin:, udpout: or tcp:")
    ap.add_argument("--baud", type=int, default=57600, help="serial baud rate; the link budget's")
    ap.add_argument("--signing-key", type=Path, help="MAVLink 2 signing key file")
    ap.add_argument("--sysid", type=int, help="the robot's system id (default: the first rover)")
    ap.add_argument("--controller-sysid", type=int, default=c.DEFAULT_CONTROLLER_SYSID)
    ap.add_argument("--json", action="store_true", help="also print the checks as one JSON line")
    args = ap.parse_args(argv)
    try:
        key = c.read_signing_key(args.signing_key) if args.signing_key else None
        suite = Suite(args.device, args.baud, key, args.sysid, args.controller_sysid)
    except (c.SigningKeyError, c.NoSuchDeviceError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    try:
        checks = suite.run()
    finally:
        suite.conn.close()
    print(table(checks))
    failed = [ch.name for ch in checks if ch.passed is False]
    unjudged = [ch.name for ch in checks if ch.passed == UNJUDGED]
    passed = sum(1 for ch in checks if ch.passed is True)
    asked = sum(1 for ch in checks if ch.passed is not None)
    verdict = "FAIL" if failed else ("INCOMPLETE" if unjudged else "PASS")
    print(
        f"\n{verdict}: {passed} of {asked} checks passed"
        + (f"; failed: {', '.join(failed)}" if failed else "")
        + (f"; not judged: {', '.join(unjudged)}" if unjudged else "")
    )
    no_script = next((ch for ch in checks if ch.name == "coopnav script" and not ch.passed), None)
    if no_script is not None:
        print(f"error: {no_script.detail}", file=sys.stderr)
    if args.json:
        print(
            json.dumps(
                {"passed": not failed and not unjudged, "checks": [ch.__dict__ for ch in checks]}
            )
        )
    return 1 if failed or unjudged else 0


if __name__ == "__main__":
    sys.exit(main())
