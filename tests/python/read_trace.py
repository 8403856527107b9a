"""Reads a shearsim trace with the Python `mcap` reader and checks it against `shearsim export`.

usage: read_trace.py TRACE CSV_DIR
Every JSON channel's messages must decode to the values of the CSV file of that channel,
in order; the scene attachment and the run summary must be present.
"""
import csv
import json
import math
import os
import sys

from mcap.reader import make_reader


def same(a, b):
    if a is None:
        return math.isnan(float(b))
    if isinstance(a, str):
        return a == b
    return float(a) == float(b) or (math.isnan(float(a)) and math.isnan(float(b)))


def main(trace, csv_dir):
    rows = {}
    with open(trace, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        attachments = [a.name for a in reader.iter_attachments()]
        assert "scene.toml" in attachments, attachments
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata["run_summary"]["status"] == "complete", metadata
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.message_encoding != "json":
                continue
            assert schema.encoding == "jsonschema"
            json.loads(schema.data)
            rows.setdefault(channel.topic, []).append((message.sequence, json.loads(message.data)))
    checked = 0
    for topic, messages in rows.items():
        messages.sort(key=lambda m: m[0])
        path = os.path.join(csv_dir, topic.strip("/").replace("/", "_") + ".csv")
        with open(path, newline="") as f:
            table = list(csv.DictReader(f))
        assert len(table) == len(messages), (topic, len(table), len(messages))
        for row, (_, body) in zip(table, messages):
            for key, value in body.items():
                assert same(value, row[key]), (topic, key, value, row[key])
                checked += 1
    print(f"{len(rows)} channels, {checked} values agree with the CSV export")
    print(f"{checked} passed, 0 failed")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
