"""A client no one here wrote: MAVSDK (mavsdk 4.x, its C++ core bundled) sees the bridge as
an autopilot of a ground rover and reads its distance sensors, attitude and parameters."""

from __future__ import annotations

import threading
import time

import pytest

from tests.mavlink.link import free_udp_port, start_bridge

mavsdk = pytest.importorskip("mavsdk")


def test_mavsdk_reads_the_bridge(tmp_path):
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import Telemetry

    rangers = tmp_path / "fake.toml"
    # Five fixed rangers 45° apart (DISTANCE_SENSOR), an obstacle 0.8 m ahead at 30°.
    rangers.write_text(
        "rays = 5\nfov_deg = 180.0\nstart_yaw_deg = 30.0\n"
        "obstacles = [{x_m = 0.9526, y_m = 0.55, radius_m = 0.3}]\n"
    )
    port = free_udp_port()
    b = start_bridge(tmp_path, "--device", f"udpout:127.0.0.1:{port}", hal_config=rangers)
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = sdk.first_autopilot(15.0)
        assert system is not None and system.has_autopilot()
        assert system.get_system_id() == 1
        got: dict[str, list] = {"distance": [], "attitude": []}
        lock = threading.Lock()

        def keep(kind):
            def on(value, *_):
                with lock:
                    got[kind].append(value)

            return on

        telemetry = Telemetry(system)
        telemetry.subscribe_distance_sensor(keep("distance"))
        telemetry.subscribe_attitude_euler(keep("attitude"))
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and min(len(v) for v in got.values()) < 10:
            time.sleep(0.1)
        with lock:
            distances, attitudes = list(got["distance"]), list(got["attitude"])
        assert attitudes and attitudes[-1].yaw_deg == pytest.approx(60.0, abs=0.1)  # NED
        ahead = [d for d in distances if d.orientation.yaw_deg == 0.0]
        assert ahead and ahead[-1].current_distance_m == pytest.approx(0.8, abs=0.011)
        assert distances[-1].maximum_distance_m == pytest.approx(1.5)
        param = Param(system)
        assert param.get_param_float("DEADMAN_S") == pytest.approx(0.3)
        names = {p.name for p in param.get_all_params().float_params}
        assert {"CTRL_SYSID", "DEADMAN_S", "MNT_HLEN_M", "SR_ATT_HZ"} <= names
    finally:
        sdk.destroy()
        b.stop()
