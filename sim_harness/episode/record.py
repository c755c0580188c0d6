"""Per-step record of a run in MCAP, written through the Foxglove SDK (opens in Foxglove).

The record's data, on JSON-schema channels (one message per control step unless noted):

- ``/run`` (once, first): arena, goal, team layout, robots, failed robots, seed, configuration
- ``/payload``: payload centre pose and velocity
- ``/robots``: every robot's position, velocity, readings, negotiated heading,
  state, heading error, command sent
- ``/neighbours``: the neighbour messages each robot used
- ``/collisions``: one message per collision event when it ends (or at the end of the run)
- ``/result`` (once, last): the run's summary

Metrics are computed from the record alone (``sim_harness.episode.metrics``), and
``coopnav-sim replay`` re-simulates its physics from these channels. The scene drawn from
the same run, in Foxglove's own schemas (``sim_harness.view.scene``), goes on channels of
the same recorder's context: the file, and a live view's WebSocket server when one is
attached to ``RunRecorder.context``, carry the same messages (docs/viewing.md).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import foxglove
from foxglove.mcap import MCAPWriteOptions
from mcap.reader import make_reader
from pydantic_core import from_json, to_json

from coopnav.transport.world_messages import HeardWire, TickReport

_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}

# A robot's row in /robots: its pose and velocity (the world's), then what its controller
# saw and decided that tick (a TickReport's fields but ``heard``), then the command sent.
POSE_FIELDS = ("x_m", "y_m", "yaw_rad", "vx_mps", "vy_mps")
CONTROL_FIELDS = tuple(f for f in TickReport.model_fields if f != "heard")
COMMAND_FIELDS = ("steering_rad", "drive_force_n")
HEARD_FIELDS = tuple(HeardWire.model_fields)


def _json_types(schema: dict[str, Any]) -> set[str]:
    """The JSON types a pydantic field's schema admits (an enum of strings is a string)."""
    if "anyOf" in schema:
        return set().union(*(_json_types(s) for s in schema["anyOf"]))
    if "$ref" in schema:  # the only referenced definitions here are string enums
        return {"string"}
    if "enum" in schema:
        return {"integer" if isinstance(v, int) else "string" for v in schema["enum"]}
    return {schema["type"]}


def _properties(model: type[Any], fields: tuple[str, ...], nullable: bool) -> dict[str, Any]:
    """The fields' JSON types from the model's own schema (``nullable``: each may also be
    null, as a robot's row is for a robot that did not report that tick)."""
    props = model.model_json_schema()["properties"]
    out = {}
    for f in fields:
        kinds = _json_types(props[f]) | ({"null"} if nullable else set())
        out[f] = {"type": sorted(kinds) if len(kinds) > 1 else kinds.pop()}
    return out


SCHEMAS: dict[str, dict[str, Any]] = {
    "/run": {
        "type": "object",
        "title": "coopnav.Run",
        "properties": {
            "arena": {"type": "object"},
            "goal_index": {"type": "integer"},
            "robots": {"type": "integer"},
            "failed": {"type": "array"},
            "seed": {"type": "integer"},
            "config": {"type": "object"},
            "layout": {"type": "object"},
            "control_hz": _NUM,
            "physics": {"type": "object"},
            "sensors": {"type": "object"},
            "drive": {"type": "object"},
        },
    },
    "/payload": {
        "type": "object",
        "title": "coopnav.Payload",
        "properties": {
            "t_s": _NUM,
            "x_m": _NUM,
            "y_m": _NUM,
            "yaw_rad": _NUM,
            "vx_mps": _NUM,
            "vy_mps": _NUM,
            "goal_distance_m": _NUM,
        },
    },
    "/robots": {
        "type": "object",
        "title": "coopnav.Robots",
        "properties": {
            "t_s": _NUM,
            "robots": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "id": {"type": "integer"},
                        "failed": {"type": "boolean"},
                        **dict.fromkeys(POSE_FIELDS, _NUM),
                        **_properties(TickReport, CONTROL_FIELDS, nullable=True),
                        **dict.fromkeys(COMMAND_FIELDS, _NUM_OR_NULL),
                    },
                },
            },
        },
    },
    "/neighbours": {
        "type": "object",
        "title": "coopnav.Neighbours",
        "properties": {
            "t_s": _NUM,
            "heard": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "receiver": {"type": "integer"},
                        **_properties(HeardWire, HEARD_FIELDS, nullable=False),
                    },
                },
            },
        },
    },
    "/collisions": {
        "type": "object",
        "title": "coopnav.Collision",
        "properties": {
            "obstacle": {"type": "integer"},
            "t_start_s": _NUM,
            "t_end_s": _NUM_OR_NULL,
            "kind": {"type": "string", "enum": ["major", "minor"]},
            "robots": {"type": "array"},
            "payload": {"type": "boolean"},
            "chassis": {"type": "boolean"},
            "displaced": {"type": "boolean"},
        },
    },
    "/result": {"type": "object", "title": "coopnav.Result"},
}


class RunRecorder:
    """Writes the record. Always ``close()`` it (it is a context manager): the
    file is finished even when a run is interrupted, so nothing recorded is lost.

    ``context`` is the Foxglove SDK context its channels log to: other channels created on
    it (the scene) go into the same file, and a WebSocket server started on it serves them
    all live."""

    def __init__(self, path: str | Path, keep: bool = False) -> None:
        """``keep``: also keep every message written, by topic, in ``kept`` (the record's
        content without reading the file back)."""
        self.path = Path(path)
        self.kept: dict[str, list[Any]] | None = {t: [] for t in SCHEMAS} if keep else None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.context = foxglove.Context()
        # One compression thread: a run's recording stays on the run's own core (benches
        # run one process per core).
        self._w = foxglove.open_mcap(
            self.path,
            allow_overwrite=True,
            context=self.context,
            writer_options=MCAPWriteOptions(profile="", compression_threads=0),
        )
        self._ch = {
            topic: foxglove.Channel(
                topic,
                message_encoding="json",
                schema=foxglove.Schema(
                    name=schema["title"],
                    encoding="jsonschema",
                    data=json.dumps(schema).encode(),
                ),
                context=self.context,
            )
            for topic, schema in SCHEMAS.items()
        }
        self.closed = False

    def write(self, topic: str, t_s: float, message: dict[str, Any]) -> None:
        if self.kept is not None:
            self.kept.setdefault(topic, []).append(message)
        # compact JSON, as json.dumps writes it but faster
        self._ch[topic].log(to_json(message), log_time=round(t_s * 1e9))

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._w.close()
            for ch in self._ch.values():
                ch.close()

    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_record(
    path: str | Path, topics: list[str] | None = None
) -> Iterator[tuple[str, float, dict[str, Any]]]:
    """(topic, t_s, message) of the data channels (JSON; not the scene's), in the order
    written (which is log-time order)."""
    with Path(path).open("rb") as f:
        reader = make_reader(f)
        for _schema, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
            if channel.message_encoding == "json":
                yield channel.topic, message.log_time / 1e9, from_json(message.data)


def read_scene(
    path: str | Path, topics: list[str] | None = None
) -> Iterator[tuple[str, str, int, Any]]:
    """(topic, schema name, log time in ns, message) of every message, in the order
    written: the scene's Foxglove messages decoded with their protobuf schemas (as
    ``mcap_protobuf`` builds them from the file), the data channels' JSON as dicts."""
    from mcap_protobuf.decoder import DecoderFactory

    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    with Path(path).open("rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
            name = schema.name if schema is not None else ""
            if channel.message_encoding == "json":
                yield channel.topic, name, message.log_time, from_json(message.data)
                continue
            if channel.id not in decoders:
                decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
            yield channel.topic, name, message.log_time, decoders[channel.id](message.data)


def load_record(path: str | Path) -> dict[str, list[Any]]:
    """Every message grouped by topic (each a list of dicts, in time order)."""
    out: dict[str, list[Any]] = {t: [] for t in SCHEMAS}
    for topic, _t, msg in read_record(path, list(SCHEMAS)):
        out.setdefault(topic, []).append(msg)
    return out
