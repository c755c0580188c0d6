"""coopnav.param: loadable as MAVProxy loads a parameter file (pymavlink's mavparm, the
code MAVProxy's ``param load`` runs), onto a robot of the ardupilot profile, over MAVLink."""

from __future__ import annotations

import time

import pytest
from pymavlink import mavparm

from coopnav.hal.mavlink import contract as c
from firmware_bridge.ardupilot import PARAM_FILE
from firmware_bridge.ardupilot.params import rover_parameters
from tests.mavlink.link import start_bridge, wait_heartbeat

M = c.M
pytest.importorskip("lupa.lua54")


def file_values() -> dict[str, float]:
    d = mavparm.MAVParmDict()
    assert d.load(str(PARAM_FILE))
    return dict(d)


def test_the_file_sets_what_the_guide_says_with_real_names():
    v = file_values()
    assert v["SCR_ENABLE"] == 1 and v["SYSID_MYGCS"] == 255 and v["INITIAL_MODE"] == c.ROVER_HOLD
    assert v["FS_THR_ENABLE"] == 1 and v["FS_GCS_ENABLE"] == 1 and v["FS_ACTION"] == 2
    assert v["SERIAL2_BAUD"] == 57 and v["SR2_EXTRA1"] == 1
    known = rover_parameters()
    assert set(v) <= set(known), set(v) - set(known)
    # the profile is the Rover as the file leaves it
    assert {n: known[n][0] for n in v} == v


def test_mavproxys_param_load_sets_the_file_on_the_robot(tmp_path):
    b = start_bridge(
        tmp_path,
        "--profile",
        "ardupilot",
        "--param",
        "FS_ACTION=0",
        "--param",
        "INITIAL_MODE=0",
        "--param",
        "FS_GCS_ENABLE=0",
    )
    conn = c.open_connection(b.agent_device, source_system=255, source_component=190)
    try:
        wait_heartbeat(b)
        conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        d = mavparm.MAVParmDict()
        conn.mav.param_request_list_send(1, 1)
        end = time.monotonic() + 30.0
        count = None
        while time.monotonic() < end and (count is None or len(d) < count):
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if m is not None:
                d[c.param_id(m)] = m.param_value
                count = m.param_count
        assert count is not None and count > 900 and len(d) == count  # a Rover's length
        assert d["FS_ACTION"] == 0
        assert d.load(str(PARAM_FILE), mav=conn)  # MAVProxy's param load
        for name in ("FS_ACTION", "INITIAL_MODE", "FS_GCS_ENABLE"):
            conn.mav.param_request_read_send(1, 1, name.encode(), -1)
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=2.0)
            assert m is not None and c.param_id(m) == name
            assert m.param_value == file_values()[name]
    finally:
        conn.close()
        status = b.stop()
    assert status["events"]["param_set"] == 3
