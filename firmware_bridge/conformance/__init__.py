"""Check a MAVLink endpoint against coopnav's robot contract (docs/mavlink.md).

    python -m firmware_bridge.conformance --device CONN [--baud B] [--signing-key FILE]
                                          [--sysid N] [--json]

What a user runs against their own robot's firmware (or ``firmware-bridge``)
before an agent drives it. The suite acts as the robot's controller (system
id ``CTRL_SYSID``, 255 by default) and checks, in order: the heartbeat, the
sensor streams and their rates, the link budget, the parameter protocol,
arming, the response to MANUAL_CONTROL, the deadman, that commands from
another system id are ignored, MAVLink 2 signing (with a key: unsigned,
forged and far-future-timestamp packets), and the heartbeat-loss failsafe.
The robot drives during the command checks: run it on blocks or in open space.

Any autopilot: what the robot drives with is judged by the contract's
``APPLIED`` where the robot sends it, else by the standard SERVO_OUTPUT_RAW
(the throttle output's PWM against its trim). Parameter types are checked
only for the contract's own parameters. On stock ArduPilot Rover (from the
heartbeat's autopilot field) the suite does what the agent does: asks for the
streams with MAV_CMD_SET_MESSAGE_INTERVAL, reads the coopnav script's CN_*
parameters by name and selects MANUAL before arming; a Rover without the
script fails on one line that says so. A check that cannot be judged (no
APPLIED and no SERVO_OUTPUT_RAW, say) is reported as such, never passed.

Prints a table (PASS, FAIL, skip: not asked for, UNJUDGED: could not be
judged); exits 0 only when every check asked for passed, 1 otherwise, 2 for
bad options.
"""
