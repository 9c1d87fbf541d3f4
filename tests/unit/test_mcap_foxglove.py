"""Recordings Foxglove opens as they are: json + jsonschema by default, the standard channels alongside,
and ``khepera convert`` for msgpack recordings. Control: a msgpack recording fails the JSON validation."""

from __future__ import annotations

import json

import jsonschema
import pytest
from mcap.reader import make_reader

from khepera.sim.arena import load_arena
from khepera.tools.record.foxglove import FoxgloveMapper
from khepera.tools.record.convert import ConvertError, convert
from khepera.tools.record.info import info
from khepera.tools.record.reader import load_messages
from tests.unit.mcap_synth import record, samples


def _check_json(path: str) -> dict[str, int]:
    """Validate every non-Foxglove message against its channel's JSON Schema; counts per encoding."""
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages():
            counts[channel.message_encoding] = counts.get(channel.message_encoding, 0) + 1
            if channel.message_encoding == "protobuf":
                assert schema.encoding == "protobuf" and schema.name.startswith("foxglove."), schema.name
                continue
            assert schema.encoding == "jsonschema", (channel.topic, schema.encoding)
            data = json.loads(msg.data)  # raises for msgpack: the control
            jsonschema.validate(data, json.loads(schema.data))
            assert msg.publish_time == int(data["stamp"] * 1e9) and msg.sequence == data["seq"]
    return counts


def _foxglove_topics(path: str) -> dict[str, str]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    return {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()
            if c.message_encoding == "protobuf"}


def test_json_recording_with_foxglove_channels_validates(tmp_path):
    path = str(tmp_path / "run.mcap")
    record(path, samples(), json=True, foxglove=FoxgloveMapper(load_arena("paper")))
    counts = _check_json(path)
    assert counts["json"] == len(samples()) and counts["protobuf"] > counts["json"] / 2
    topics = _foxglove_topics(path)
    assert topics["khepera/k1/viz/truth"] == "foxglove.PoseInFrame" and topics["khepera/k1/viz/arena"] == \
        "foxglove.SceneUpdate"
    assert all(c["invalid"] == 0 for c in info(path)["channels"])
    assert len(load_messages(path)["khepera/k1/odometry"]) == 180  # readers skip the Foxglove channels


def test_convert_turns_msgpack_into_the_foxglove_readable_form(tmp_path):
    src, dst = str(tmp_path / "packed.mcap"), str(tmp_path / "open.mcap")
    record(src, samples())
    with pytest.raises(ValueError):  # the control: msgpack is not json
        _check_json(src)
    report = convert(src, dst)
    assert "with the Foxglove channels" in report
    assert _check_json(dst)["json"] == len(samples())
    assert "khepera/k1/viz/arena" in _foxglove_topics(dst)  # the arena came from the recording's metadata
    assert load_messages(dst)["khepera/k1/goal"] == load_messages(src)["khepera/k1/goal"]
    again = str(tmp_path / "again.mcap")
    convert(dst, again)  # Foxglove channels of the input are rebuilt, not doubled
    assert sum(_check_json(again).values()) == sum(_check_json(dst).values())
    with pytest.raises(ConvertError, match="another file"):
        convert(dst, dst)
