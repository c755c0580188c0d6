"""Stock ArduPilot Rover's parameters as the ``--profile ardupilot`` robot has them: each
with ArduPilot's own type (INT8, INT16, INT32, REAL32; the value sent as a float), at
its default or the shipped coopnav.param's value, in a list of a Rover's length. The
sources are named beside the values."""

from __future__ import annotations

from coopnav.hal.mavlink import contract as c

M = c.M

INT8, INT16, INT32, REAL32 = (
    M.MAV_PARAM_TYPE_INT8,
    M.MAV_PARAM_TYPE_INT16,
    M.MAV_PARAM_TYPE_INT32,
    M.MAV_PARAM_TYPE_REAL32,
)
RADIO_MIN, RADIO_MAX, RADIO_TRIM = 1100, 1900, 1500  # RCn_MIN, RCn_MAX, RCn_TRIM
INT_RANGES = {INT8: (-128, 127), INT16: (-32768, 32767), INT32: (-(2**31), 2**31 - 1)}


def rover_parameters(new_names: bool = False) -> dict[str, tuple[float, int]]:
    """A Rover's parameter list as the shipped parameter file leaves it: the ones the agent
    and the failsafes use with their real names and types, and the rest of a Rover's
    groups (RC and servo channels, stream rates, rangefinders, ...) to its length."""
    gcs = "MAV_GCS_SYSID" if new_names else "SYSID_MYGCS"
    p: dict[str, tuple[float, int]] = {
        "SYSID_THISMAV": (1, INT16),
        gcs: (255, INT16),
        "SCR_ENABLE": (1, INT8),
        "SCR_HEAP_SIZE": (100000, INT32),
        "ARMING_REQUIRE": (1, INT8),
        "ARMING_CHECK": (1, INT32),
        "INITIAL_MODE": (c.ROVER_HOLD, INT8),
        "FS_ACTION": (2, INT8),
        "FS_TIMEOUT": (1.0, REAL32),
        "FS_THR_ENABLE": (1, INT8),
        "FS_THR_VALUE": (910, INT16),
        "FS_GCS_ENABLE": (1, INT8),
        "FS_GCS_TIMEOUT": (2.0, REAL32),
        "FS_CRASH_CHECK": (1, INT8),
        "FS_OPTIONS": (0, INT32),
        "RC_OVERRIDE_TIME": (0.5, REAL32),
        "RC_FS_TIMEOUT": (1.0, REAL32),
        "RCMAP_ROLL": (1, INT8),
        "RCMAP_PITCH": (2, INT8),
        "RCMAP_THROTTLE": (3, INT8),
        "RCMAP_YAW": (4, INT8),
        "MODE_CH": (8, INT8),
        "CRUISE_SPEED": (2.0, REAL32),
        "CRUISE_THROTTLE": (50, INT8),
    }
    for k in range(1, 7):
        p[f"MODE{k}"] = (0, INT8)
    for port in range(7):
        p[f"SERIAL{port}_PROTOCOL"] = (2 if port in (0, 1, 2) else -1, INT8)
        p[f"SERIAL{port}_BAUD"] = (57, INT32)
        p[f"SERIAL{port}_OPTIONS"] = (0, INT16)
    rates = {"RAW_SENS": 0, "EXT_STAT": 1, "RC_CHAN": 1, "RAW_CTRL": 0, "POSITION": 0}
    rates |= {"EXTRA1": 1, "EXTRA2": 0, "EXTRA3": 1, "PARAMS": 10, "ADSB": 0}
    for port in range(7):
        for name, hz in rates.items():
            p[f"SR{port}_{name}"] = (hz, INT16)
    for ch in range(1, 17):
        p |= {
            f"RC{ch}_MIN": (RADIO_MIN, INT16),
            f"RC{ch}_TRIM": (RADIO_TRIM, INT16),
            f"RC{ch}_MAX": (RADIO_MAX, INT16),
            f"RC{ch}_REVERSED": (0, INT8),
            f"RC{ch}_DZ": (30 if ch in (1, 3) else 0, INT16),
            f"RC{ch}_OPTION": (0, INT16),
        }
        function = {1: 26, 3: 70}.get(ch, 0)
        p |= {
            f"SERVO{ch}_MIN": (RADIO_MIN, INT16),
            f"SERVO{ch}_MAX": (RADIO_MAX, INT16),
            f"SERVO{ch}_TRIM": (RADIO_TRIM, INT16),
            f"SERVO{ch}_REVERSED": (0, INT8),
            f"SERVO{ch}_FUNCTION": (function, INT16),
        }
    fields = ("TYPE", "PIN", "SCALING", "OFFSET", "FUNCTION", "MIN_CM", "MAX_CM", "STOP_PIN")
    fields += ("RMETRIC", "PWRRNG", "GNDCLEAR", "ADDR", "POS_X", "POS_Y", "POS_Z", "ORIENT")
    for k in range(1, 10):
        for f in fields:
            p[f"RNGFND{k}_{f}"] = (0, REAL32 if f in ("SCALING", "OFFSET") else INT16)
    p |= {"PRX1_TYPE": (2, INT8), "PRX1_ORIENT": (0, INT8), "PRX1_YAW_CORR": (0, INT16)}
    for k in range(1, 7):
        p |= {f"PRX1_IGN_ANG{k}": (0, INT16), f"PRX1_IGN_WID{k}": (0, INT8)}
    p |= {"PRX1_MIN": (0.0, REAL32), "PRX1_MAX": (0.0, REAL32)}
    groups = {
        "ATC_STR_RAT": ("P", "I", "D", "FF", "IMAX", "FLTT", "FLTE", "FLTD", "SMAX"),
        "ATC_SPEED": ("P", "I", "D", "FF", "IMAX", "FLTT", "FLTE", "FLTD", "SMAX"),
        "WP": ("SPEED", "RADIUS", "OVERSHOOT", "PIVOT_ANGLE", "PIVOT_RATE", "ACCEL", "JERK"),
        "INS": tuple(
            f"{a}{i}{x}"
            for a in ("ACCOFFS", "ACCSCAL", "GYROFFS")
            for i in ("", "2", "3")
            for x in ["_X", "_Y", "_Z"]
        ),
        "COMPASS": tuple(
            f"{a}{i}{x}"
            for a in ("OFS", "DIA", "ODI", "MOT")
            for i in ("", "2", "3")
            for x in ["_X", "_Y", "_Z"]
        ),
        "EK3": tuple(
            f"{a}"
            for a in (
                "ENABLE",
                "GPS_TYPE",
                "VELNE_M_NSE",
                "VELD_M_NSE",
                "POSNE_M_NSE",
                "ALT_M_NSE",
                "MAG_M_NSE",
                "YAW_M_NSE",
                "GYRO_P_NSE",
                "ACC_P_NSE",
                "WIND_P_NSE",
                "IMU_MASK",
                "SRC1_POSXY",
                "SRC1_VELXY",
                "SRC1_POSZ",
                "SRC1_VELZ",
                "SRC1_YAW",
            )
        ),
        "BATT": (
            "MONITOR",
            "CAPACITY",
            "VOLT_PIN",
            "CURR_PIN",
            "VOLT_MULT",
            "AMP_PERVLT",
            "AMP_OFFSET",
            "LOW_VOLT",
            "LOW_MAH",
            "CRT_VOLT",
            "CRT_MAH",
            "FS_LOW_ACT",
            "FS_CRT_ACT",
            "ARM_VOLT",
        ),
        "LOG": ("BITMASK", "BACKEND_TYPE", "FILE_BUFSIZE", "DISARMED", "REPLAY", "FILE_DSRMROT"),
    }
    for g, names in groups.items():
        for n in names:
            p[f"{g}_{n}"] = (0.0, REAL32)
    for inst in range(2, 10):  # further instances of the monitors a board may carry
        for n in groups["BATT"]:
            p[f"BATT{inst}_{n}"] = (0.0, REAL32)
    for k in range(1, 33):  # the relays, the GPIO and the auxiliary functions
        p |= {f"RELAY{k}_FUNCTION": (0, INT8), f"RELAY{k}_PIN": (-1, INT8)}
        p |= {f"BTN_FUNC{k}": (0, INT16)} if k <= 4 else {}
    for k in range(1, 17):
        p |= {f"MOT_{k}_ORDER": (0, INT8)}
    items = ("ALTITUDE", "BAT_VOLT", "RSSI", "CURRENT", "BATUSED", "SATS", "FLTMODE", "MESSAGE")
    items += ("GSPEED", "HORIZON", "HOME", "HEADING", "THROTTLE", "COMPASS", "WIND", "ASPEED")
    items += ("VSPEED", "ESCTEMP", "ESCRPM", "ESCAMPS", "GPSLAT", "GPSLONG", "ROLL", "PITCH")
    items += ("TEMP", "HDOP", "WAYPOINT", "XTRACK", "DIST", "STATS")
    for screen in (1, 2):  # an OSD's screens: each item's enable and place
        for item in items:
            for f in ("EN", "X", "Y"):
                p[f"OSD{screen}_{item}_{f}"] = (0, INT8)
    return p
