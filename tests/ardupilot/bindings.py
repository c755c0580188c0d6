"""The ArduPilot scripting bindings coopnav.lua may call, with their arguments, as data.

Copied by hand from ArduPilot's own binding description,
``libraries/AP_Scripting/docs/docs.lua`` in the ArduPilot/ardupilot repository (the
EmmyLua annotations ``---@param`` of each ``function``), in the version that
documents ``gcs:last_seen`` (83,877 characters). A method's ``self`` is not an
argument. An argument ending in ``?`` is optional there; none of these is.
"""

from __future__ import annotations

SOURCE = "ArduPilot/ardupilot libraries/AP_Scripting/docs/docs.lua"

BINDINGS: dict[str, tuple[str, ...]] = {
    "millis": (),
    "param:add_table": ("table_key", "prefix", "num_params"),
    "param:add_param": ("table_key", "param_num", "name", "default_value"),
    "param:get": ("name",),
    "analog:channel": (),
    "AP_HAL__AnalogSource_ud:set_pin": ("pin_number",),
    "AP_HAL__AnalogSource_ud:voltage_average": (),
    "gcs:send_named_float": ("name", "value"),
    "gcs:send_text": ("severity", "text"),
    "gcs:last_seen": (),
    "mavlink:init": ("num_rx_msgid", "msg_queue_length"),
    "mavlink:register_rx_msgid": ("msg_id",),
    "mavlink:receive_chan": (),
    "arming:is_armed": (),
    "arming:disarm": (),
    "vehicle:get_mode": (),
    "vehicle:set_mode": ("mode_number",),
    "rc:get_channel": ("chan_num",),
    "RC_Channel_ud:set_override": ("PWM",),
    "SRV_Channels:get_output_scaled": ("function_num",),
    "uint32_t_ud:tofloat": (),
}

# What the names stand for in docs.lua (a class's methods are written CLASS:NAME there,
# a singleton's too; userdata classes end in _ud).
GLOBALS = sorted(
    {
        name.split(":")[0]
        for name in BINDINGS
        if ":" in name and not name.split(":")[0].endswith("_ud")
    }
    | {"millis"}
)
