"""Opening a Zenoh session from the user's configuration file.

The file is passed to Zenoh unchanged (endpoints, scouting, TLS, access
control). ``listen``/``connect`` endpoints given on the command line are
added on top. Without a file: peer mode, default scouting, and a link lease
of 2 s instead of Zenoh's 10 s, so a robot that vanishes is noticed quickly.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import zenoh

DEFAULT_LEASE_MS = 2000


class ZenohConfigError(ValueError):
    """The Zenoh configuration could not be loaded or a session could not be opened."""


def make_config(
    path: str | Path | None = None,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
) -> zenoh.Config:
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise ZenohConfigError(f"{p}: Zenoh configuration file not found")
        try:
            conf = zenoh.Config.from_file(str(p))
        except Exception as exc:  # zenoh raises ZError with the parser's message
            raise ZenohConfigError(f"{p}: invalid Zenoh configuration: {exc}") from None
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("transport/link/tx/lease", str(DEFAULT_LEASE_MS))
    try:
        if listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    except Exception as exc:
        raise ZenohConfigError(f"invalid Zenoh endpoint in {listen or connect}: {exc}") from None
    return conf


def open_session(
    path: str | Path | None = None,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
) -> zenoh.Session:
    conf = make_config(path, listen, connect)
    try:
        return zenoh.open(conf)
    except Exception as exc:
        where = f" ({path})" if path is not None else ""
        raise ZenohConfigError(f"cannot open a Zenoh session{where}: {exc}") from None


def loopback_config_text(listen_port: int | None, connect_ports: list[int]) -> str:
    """A JSON5 configuration for one machine: multicast scouting off, explicit endpoints.

    ``listen_port`` 0 or ``None`` listens on an ephemeral port."""
    conf = {
        "mode": "peer",
        "listen": {"endpoints": [f"tcp/127.0.0.1:{listen_port or 0}"]},
        "connect": {"endpoints": [f"tcp/127.0.0.1:{p}" for p in connect_ports]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tx": {"lease": DEFAULT_LEASE_MS}}},
    }
    return json.dumps(conf, indent=2)


def undeclare_all(entities: Iterable[Any], log: logging.Logger) -> None:
    """Undeclare Zenoh entities (publishers, subscribers, tokens) at shutdown; one that
    fails (its session already closing) is logged and the rest still go."""
    for entity in entities:
        try:
            entity.undeclare()
        except Exception as exc:
            log.debug("undeclare failed: %s", exc)


CLOSE_TIMEOUT_S = 2.0


def close_session(
    session: zenoh.Session, log: logging.Logger, timeout_s: float = CLOSE_TIMEOUT_S
) -> bool:
    """Close ``session``, waiting at most ``timeout_s``; whether it closed in time.

    Zenoh's close waits for its peers (about 10 s, then ``ZError: close operation timed
    out``) when one of them is frozen; a process that is stopping does not wait that
    long, and never lets the error escape."""
    done = threading.Event()
    failed: list[BaseException] = []

    def close() -> None:
        try:
            session.close()
        except Exception as exc:
            failed.append(exc)
        finally:
            done.set()

    threading.Thread(target=close, name="zenoh-close", daemon=True).start()
    if not done.wait(timeout_s):
        log.warning("the Zenoh session did not close within %g s (a peer not answering)", timeout_s)
        return False
    if failed:
        log.warning("closing the Zenoh session: %s", failed[0])
        return False
    return True


def add_zenoh_options(parser: argparse.ArgumentParser) -> None:
    """The options every coopnav process on Zenoh takes (``coopnav-agent``,
    ``coopnav-sim world``): the configuration file, extra endpoints, the team key."""
    g = parser.add_argument_group("Zenoh")
    g.add_argument("--zenoh-config", type=Path, help="Zenoh configuration file, used unchanged")
    g.add_argument("--connect", action="append", default=[], help="Zenoh endpoint to connect to")
    g.add_argument("--listen", action="append", default=[], help="Zenoh endpoint to listen on")
    g.add_argument("--team-key", type=Path, help="file with the team's shared secret")


def session_from_options(args: argparse.Namespace) -> zenoh.Session:
    """A session opened as ``add_zenoh_options``'s options say."""
    return open_session(args.zenoh_config, args.listen, args.connect)
