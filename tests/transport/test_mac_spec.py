"""The team-key tag as docs/zenoh.md specifies it: the doc's own code block, run here,
must reproduce the tags of live publishers (a bus and a world link) byte for byte."""

from __future__ import annotations

import re
import threading
import time
from pathlib import Path

import pytest

from coopnav.core import NeighbourState
from coopnav.transport import keys
from coopnav.transport.auth import TAG_BYTES, TeamKey
from coopnav.transport.messages import Envelope
from coopnav.transport.zenoh_bus import ZenohBus
from coopnav.transport.zenoh_session import loopback_config_text, open_session
from sim_harness.serve.processes import free_tcp_port

DOC = Path(__file__).resolve().parents[2] / "docs" / "zenoh.md"


def spec() -> dict:
    """The functions of the doc's ``mac-spec`` code block."""
    text = DOC.read_text()
    m = re.search(r"<!-- mac-spec -->\s*```python\n(.*?)```", text, re.S)
    assert m, "docs/zenoh.md has no mac-spec code block"
    scope: dict = {}
    exec(compile(m.group(1), str(DOC), "exec"), scope)
    return scope


@pytest.mark.parametrize(
    "key_file",
    [
        b"9f" * 32 + b"\n",  # hex text, as the docs generate it: its ASCII bytes are the key
        b"  a secret of sixteen bytes or more \r\n",
        bytes(range(256)) * 2,  # longer than 64 bytes: hashed down
    ],
    ids=["hex-text", "text", "long-binary"],
)
def test_the_documented_tag_is_what_live_publishers_append(tmp_path: Path, key_file) -> None:
    team_tag, payload = spec()["team_tag"], spec()["payload"]
    path = tmp_path / "team.key"
    path.write_bytes(key_file)
    key = TeamKey.from_file(path)
    port = free_tcp_port()
    (tmp_path / "a.json5").write_text(loopback_config_text(port, []))
    (tmp_path / "b.json5").write_text(loopback_config_text(0, [port]))
    sa, sb = open_session(tmp_path / "a.json5"), open_session(tmp_path / "b.json5")
    got: list[tuple[str, bytes]] = []
    lock = threading.Lock()

    def on_sample(sample) -> None:
        with lock:
            got.append((str(sample.key_expr), sample.payload.to_bytes()))

    sub = sb.declare_subscriber(f"{keys.PREFIX}/t/**", on_sample)
    bus = ZenohBus(sa, "t", 0, 12345, key=key)
    try:
        end = time.monotonic() + 10.0
        seq = 0
        while time.monotonic() < end:
            seq += 1
            bus.publish(Envelope("t", 12345, seq, seq / 60, NeighbourState(0, 0.1), (1.0, 2.0)))
            with lock:
                kinds = {k.rsplit("/", 1)[-1] for k, _ in got}
            if {"state", "beacon", "hello"} <= kinds:
                break
            time.sleep(0.02)
        with lock:
            samples = list(got)
        assert {"state", "beacon", "hello"} <= {k.rsplit("/", 1)[-1] for k, _ in samples}
        for key_expr, data in samples:
            message, tag = data[:-TAG_BYTES], data[-TAG_BYTES:]
            assert team_tag(key_file, key_expr, message) == tag, key_expr
            assert payload(key_file, key_expr, message) == data
            # Bound to the key expression: the same message on another key does not verify.
            other = key_expr.replace("/robot/0/", "/robot/1/")
            assert team_tag(key_file, other, message) != tag
    finally:
        bus.close()
        sub.undeclare()
        sa.close()
        sb.close()


def test_the_documented_secret_is_the_key_files_text_not_its_decoded_bytes() -> None:
    team_tag = spec()["team_tag"]
    text = b"00" * 32
    assert team_tag(text, "k", b"m") == TeamKey(text).sign("k", b"m")
    assert team_tag(text, "k", b"m") != TeamKey(bytes(32)).sign("k", b"m")
