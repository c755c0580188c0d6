"""Stock ArduPilot Rover as a coopnav robot: ``coopnav.lua`` (the script that serves the
contract's robot side from ArduPilot's scripting engine), ``coopnav.param`` (the
parameters it needs), and ``host`` (the script run in Lua 5.4 against stand-ins for
ArduPilot's bindings, as ``firmware-bridge --profile ardupilot`` and the tests run it).
docs/ardupilot.md is the guide."""

from firmware_bridge.ardupilot.host import PARAM_FILE, SCRIPT

__all__ = ["PARAM_FILE", "SCRIPT"]
