"""A deliberately broken robot for the conformance suite's tests: firmware-bridge on the
fake HAL with one fault (``--fault no-heartbeat``: it never sends a heartbeat;
``--fault no-deadman``: it keeps driving when commands stop; ``--fault no-applied``: it
never says what it applies, neither DEBUG_VECT APPLIED nor SERVO_OUTPUT_RAW)."""

from __future__ import annotations

import sys
from typing import Any

from firmware_bridge import bridge, cli


class NoHeartbeat(bridge.Bridge):
    def send_batch(self, msgs: list[Any]) -> None:
        super().send_batch([m for m in msgs if m.get_type() != "HEARTBEAT"])


class NoDeadman(bridge.Bridge):
    def _failsafes(self, now: float) -> None:
        self.cmd_t = now  # every command is as if it just came: the deadman never acts
        super()._failsafes(now)


def _not_applied(msg: Any) -> bool:
    from coopnav.hal.mavlink import contract as c

    return not (msg.get_type() == "DEBUG_VECT" and c.debug_name(msg) == c.APPLIED_NAME)


class NoApplied(bridge.Bridge):
    def send(self, msg: Any) -> None:
        if _not_applied(msg):
            super().send(msg)

    def send_batch(self, msgs: list[Any]) -> None:
        super().send_batch([m for m in msgs if _not_applied(m)])


def main() -> int:
    argv = sys.argv[1:]
    i = argv.index("--fault")
    fault = argv[i + 1]
    del argv[i : i + 2]
    cls: Any = {"no-heartbeat": NoHeartbeat, "no-deadman": NoDeadman, "no-applied": NoApplied}[
        fault
    ]
    bridge.Bridge = cls  # firmware_bridge.cli builds the bridge by this name
    return cli.main(argv)


if __name__ == "__main__":
    sys.exit(main())
