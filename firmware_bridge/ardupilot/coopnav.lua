--[[
coopnav.lua: the robot's side of coopnav's MAVLink contract on stock ArduPilot Rover.

Copy it to the autopilot's APM/scripts/ folder, load coopnav.param, reboot
(docs/ardupilot.md). It only ever stops the rover; it never arms it, never
selects a driving mode and never sets an output other than neutral, so it cannot
drive against the pilot or the firmware's own failsafes. It:

- creates the contract's parameters under CN_ (param:add_table), so an agent
  reads the robot's place on the payload, its limits and its team by name;
- reads a light sensor of two or four photodiodes on analog pins and sends the
  light's bearing as NAMED_VALUE_FLOAT LIGHT (rad, clockwise from forward; NaN
  when no diode sees it) at CN_SR_LIGHT_HZ;
- sends what the rover applies, from the servo outputs, and why: CN_STEER and
  CN_THR (-1..1) and CN_WHY (0 command, 1 deadman, 2 failsafe, 3 disarmed), at
  1 Hz and at once when the reason changes;
- the deadman: no MANUAL_CONTROL from SYSID_MYGCS for CN_DEADMAN_S while armed in
  a driving mode: neutral throttle (an RC override of the throttle channel at its
  trim, renewed each cycle), steering held;
- the heartbeat failsafe: no heartbeat from SYSID_MYGCS for CN_HB_LOSS_S (after
  one was seen): HOLD and disarm, CN_WHY 2 until heartbeats return.

Bindings used, as libraries/AP_Scripting/docs/docs.lua describes them: millis,
param:add_table, param:add_param, param:get, analog:channel and its set_pin and
voltage_average, gcs:send_named_float, gcs:send_text, gcs:last_seen,
mavlink:init, mavlink:register_rx_msgid, mavlink:receive_chan, arming:is_armed,
arming:disarm, vehicle:get_mode, vehicle:set_mode, rc:get_channel,
RC_Channel_ud:set_override, SRV_Channels:get_output_scaled.
--]]

local PARAM_TABLE_KEY = 77 -- must not clash with another script's table key
local PREFIX = "CN_"
local PERIOD_MS = 20 -- 50 Hz: the deadman acts within 20 ms of its limit
local MANUAL_CONTROL_ID = 69
local MODE_HOLD = 4 -- Rover/mode.h
local DRIVING_MODES = { [0] = true, [1] = true, [3] = true } -- MANUAL, ACRO, STEERING
local K_STEERING, K_THROTTLE = 26, 70 -- SRV_Channel functions GroundSteering, Throttle
local WHY_COMMAND, WHY_DEADMAN, WHY_FAILSAFE, WHY_DISARMED = 0, 1, 2, 3
local SEV_CRITICAL, SEV_WARNING, SEV_INFO = 2, 4, 6
local NAN = 0 / 0

-- name, default: the contract's parameters (docs/mavlink.md), then the light sensor's
local PARAMS = {
  { "DEADMAN_S", 0.3 }, { "HB_LOSS_S", 1.5 }, { "SR_LIGHT_HZ", 10 },
  { "ROBOT_ID", 0 }, { "TEAM_SIZE", 0 }, { "STEER_LIM_DEG", 35 }, { "DRIVE_MAX_N", 20 },
  { "RNG_MAX_M", 0 }, { "MNT_X_M", 0 }, { "MNT_Y_M", 0 }, { "MNT_HLEN_M", 0 },
  { "MNT_YAW_DEG", 0 }, { "MNT_HWID_M", 0 },
  { "LGT_N", 0 }, -- photodiodes: 0 none, 2 (front-left, front-right) or 4 (front, right, back, left)
  { "LGT_PIN1", -1 }, { "LGT_PIN2", -1 }, { "LGT_PIN3", -1 }, { "LGT_PIN4", -1 },
  { "LGT_MIN_V", 0.05 }, -- below this on every diode: not seen
}

assert(param:add_table(PARAM_TABLE_KEY, PREFIX, #PARAMS), "coopnav: cannot add the CN_ table")
for i, p in ipairs(PARAMS) do
  assert(param:add_param(PARAM_TABLE_KEY, i, p[1], p[2]), "coopnav: cannot add CN_" .. p[1])
end

local function get(name)
  return param:get(PREFIX .. name)
end

local function gcs_sysid()
  return param:get("SYSID_MYGCS") or param:get("MAV_GCS_SYSID") or 255
end

-- The diodes' directions, degrees clockwise from forward.
local LAYOUTS = { [2] = { -45, 45 }, [4] = { 0, 90, 180, 270 } }

local diodes = {} -- { source, angle_rad }
local function setup_light()
  local n = math.floor(get("LGT_N") or 0)
  local layout = LAYOUTS[n]
  if n ~= 0 and not layout then
    gcs:send_text(SEV_WARNING, string.format("coopnav: CN_LGT_N %d: use 0, 2 or 4", n))
    return
  end
  for i = 1, (layout and #layout or 0) do
    local pin = math.floor(get("LGT_PIN" .. i) or -1)
    local source = analog:channel()
    if pin < 0 or not source or not source:set_pin(pin) then
      gcs:send_text(SEV_WARNING, string.format("coopnav: light diode %d: no analog pin %d", i, pin))
      diodes = {}
      return
    end
    diodes[#diodes + 1] = { source, math.rad(layout[i]) }
  end
end

-- The light's bearing: the diodes' voltages summed as vectors along their directions
-- (exact for cosine-response diodes within the arrangement's field), NaN when none sees it.
local function light_bearing()
  if #diodes == 0 then
    return nil
  end
  local x, y, brightest = 0.0, 0.0, 0.0
  for _, d in ipairs(diodes) do
    local v = d[1]:voltage_average()
    brightest = math.max(brightest, v)
    x = x + v * math.cos(d[2])
    y = y + v * math.sin(d[2])
  end
  if brightest < (get("LGT_MIN_V") or 0.05) then
    return NAN
  end
  return math.atan(y, x)
end

mavlink:init(1, 10)
mavlink:register_rx_msgid(MANUAL_CONTROL_ID)

-- mavlink:receive_chan gives the C structure mavlink_message_t: sysid is one byte at 8
-- and the message id three bytes at 10 in the 291-byte layout, a 4-byte sysid at 8 and
-- the id at 13 in the 298-byte layout of newer firmware (modules/MAVLink/mavlink_msgs.lua).
local function header(msg)
  if #msg >= 298 then
    return string.unpack("<I4", msg, 8), string.unpack("<I3", msg, 13)
  end
  return string.byte(msg, 8), string.unpack("<I3", msg, 10)
end

local last_command_ms = nil -- the latest MANUAL_CONTROL from the GCS
local function take_commands()
  local gcs_id = gcs_sysid()
  while true do
    local msg, _, t_ms = mavlink:receive_chan()
    if not msg then
      return
    end
    local sysid, msgid = header(msg)
    if msgid == MANUAL_CONTROL_ID and sysid == gcs_id then
      last_command_ms = t_ms:tofloat()
    end
  end
end

local function neutral_throttle()
  local chan = rc:get_channel(param:get("RCMAP_THROTTLE") or 3)
  local trim = param:get(string.format("RC%d_TRIM", param:get("RCMAP_THROTTLE") or 3))
  if chan then
    chan:set_override(math.floor(trim or 1500))
  end
end

local failsafe = false
local why = nil
local next_applied_ms, next_light_ms = 0, 0

local function send_applied(now, reason)
  if reason ~= why or now >= next_applied_ms then
    next_applied_ms = now + 1000
    why = reason
    gcs:send_named_float("CN_STEER", SRV_Channels:get_output_scaled(K_STEERING) / 4500)
    gcs:send_named_float("CN_THR", SRV_Channels:get_output_scaled(K_THROTTLE) / 100)
    gcs:send_named_float("CN_WHY", reason)
  end
end

local function update()
  local now = millis():tofloat()
  take_commands()
  local armed = arming:is_armed()
  local seen = gcs:last_seen():tofloat()
  local silent_ms = now - seen
  -- the heartbeat failsafe: HOLD and disarm, once per loss
  if seen > 0 and silent_ms > 1000 * get("HB_LOSS_S") then
    if not failsafe then
      failsafe = true
      vehicle:set_mode(MODE_HOLD)
      arming:disarm()
      gcs:send_text(SEV_CRITICAL, string.format(
        "coopnav: no heartbeat from GCS %d for %.1f s: HOLD, disarmed", gcs_sysid(), get("HB_LOSS_S")))
    end
  elseif failsafe then
    failsafe = false
    gcs:send_text(SEV_INFO, "coopnav: GCS heartbeat back; arm again to drive")
  end
  local reason = WHY_COMMAND
  if failsafe then
    reason = WHY_FAILSAFE
  elseif not armed then
    reason = WHY_DISARMED
  elseif DRIVING_MODES[vehicle:get_mode()] and (
      last_command_ms == nil or now - last_command_ms > 1000 * get("DEADMAN_S")) then
    neutral_throttle() -- the deadman: renewed each cycle while no command comes
    reason = WHY_DEADMAN
  end
  send_applied(now, reason)
  local hz = get("SR_LIGHT_HZ") or 0
  if hz > 0 and now >= next_light_ms then
    next_light_ms = now + 1000 / hz
    local bearing = light_bearing()
    if bearing ~= nil then
      gcs:send_named_float("LIGHT", bearing)
    end
  end
end

setup_light()
gcs:send_text(SEV_INFO, string.format("coopnav: script running, %d light diodes", #diodes))

-- A script error must not stop the script for good: say it, and try again in a second
-- (ArduPilot's own failsafes, FS_GCS_ENABLE and FS_THR_ENABLE, still hold meanwhile).
local function protected()
  local ok, err = pcall(update)
  if not ok then
    gcs:send_text(SEV_CRITICAL, "coopnav: " .. tostring(err))
    return protected, 1000
  end
  return protected, PERIOD_MS
end

return protected, PERIOD_MS
