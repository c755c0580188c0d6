"""Every decoder of bytes from outside, fed anything: negotiation and world messages, the
team-key seal, and the files a user hands over (controller, backend and arena files).
Only the decoders' own errors come out: ``MessageError`` with a drop reason for the
network, ``ConfigError`` naming the file for files."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coopnav.config_files import load_config
from coopnav.core.model import ConfigError
from coopnav.hal.registry import load_backend_config
from coopnav.transport.auth import TeamKey, unseal
from coopnav.transport.handshake import HelloMessage
from coopnav.transport.messages import MessageError, decode
from coopnav.transport.world_messages import (
    ActMessage,
    EndMessage,
    JoinMessage,
    ReportMessage,
    SenseMessage,
    decode_world,
)
from sim_harness.world.arena import load_arena

SETTINGS = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
KEY = TeamKey(b"k" * 32)

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=20),
    lambda inner: (
        st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=12), inner, max_size=6)
    ),
    max_leaves=25,
)
# Objects shaped like the real ones, with keys from the real schemas, so that validation
# goes deep rather than stopping at the first unknown key.
KEYS = [
    "v",
    "msg",
    "team",
    "robot_id",
    "incarnation",
    "seq",
    "t_s",
    "state",
    "tick",
    "run",
    "to",
    "challenge",
    "echo",
    "bye",
    "yaw_rad",
    "angles_rad",
    "ranges_m",
    "mounting",
    "x_m",
    "y_m",
    "half_length_m",
    "steering_rad",
    "drive_force_n",
    "report",
    "reason",
    "theta_social_rad",
    "d_obs_m",
    "position_m",
    "negotiation",
    "sensing",
    "motion",
    "size_m",
    "obstacles",
    "start",
    "goals",
    "radius_m",
    "type",
    "device",
    "baud",
    "rays",
    "fov_deg",
    "period_s",
]
shaped = st.dictionaries(st.sampled_from(KEYS), json_values, max_size=10)
WORLD_MODELS = (SenseMessage, ActMessage, ReportMessage, EndMessage, JoinMessage, HelloMessage)


@SETTINGS
@given(st.binary(max_size=400))
def test_random_bytes_are_a_drop_with_a_reason(data):
    for dec in (
        decode,
        *(lambda d, m=m: decode_world(d, m) for m in WORLD_MODELS),
    ):
        try:
            dec(data)
        except MessageError as exc:
            assert exc.reason


@SETTINGS
@given(st.one_of(shaped, json_values))
def test_any_json_is_a_message_or_a_drop_with_a_reason(obj):
    data = json.dumps(obj).encode()
    for model in WORLD_MODELS:
        try:
            decode_world(data, model)
        except MessageError as exc:
            assert exc.reason
    try:
        decode(data)
    except MessageError as exc:
        assert exc.reason


@SETTINGS
@given(st.binary(max_size=80), st.text(max_size=40))
def test_the_seal_refuses_what_it_did_not_sign(payload, key_expr):
    got = unseal(KEY, key_expr, payload)
    assert got is None or KEY.verify(key_expr, got, payload[len(got) :])


def _file(suffix: str, content: bytes) -> Path:
    f = tempfile.NamedTemporaryFile(suffix=suffix, delete=False)  # noqa: SIM115
    f.write(content)
    f.close()
    return Path(f.name)


LOADERS = (
    load_config,
    load_arena,
    lambda p: load_backend_config("fake", p),
    lambda p: load_backend_config("mavlink", p),
    lambda p: load_backend_config("sim", p),
)


@SETTINGS
@given(st.one_of(st.binary(max_size=200), shaped.map(lambda o: json.dumps(o).encode())))
def test_any_file_is_a_configuration_or_an_error_naming_it(content):
    for suffix in (".json", ".toml"):
        path = _file(suffix, content)
        try:
            for load in LOADERS:
                try:
                    load(path)
                except ConfigError as exc:
                    assert str(path) in str(exc) or "backend" in str(exc)
        finally:
            path.unlink()
