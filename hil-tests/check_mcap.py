#!/usr/bin/env python3
"""Reads MCAP files with the reference Python readers (PyPI `mcap` and `mcap-ros2-support`, an
independent CDR and ros2msg implementation) and checks that every message decodes.

Usage: check_mcap.py FILE.mcap...   Exits 1 with the file, topic and error on the first failure.
"""
import json
import sys
from collections import Counter

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def check(path):
    counts = Counter()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None, f"{path}: no summary section"
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg", (path, channel.topic, schema.encoding)
            assert channel.message_encoding == "cdr", (path, channel.topic)
            counts[(channel.topic, schema.name)] += 1
            if schema.name == "nav_msgs/msg/OccupancyGrid":
                assert len(decoded.data) == decoded.info.width * decoded.info.height, channel.topic
            if schema.name == "sensor_msgs/msg/Image":
                assert len(decoded.data) >= decoded.step * decoded.height, channel.topic
            if channel.topic.endswith("decision"):
                json.loads(decoded.data)
    total = sum(counts.values())
    assert total == summary.statistics.message_count, (path, total)
    print(f"{path}: {total} messages decoded by mcap-ros2-support")
    for (topic, name), n in sorted(counts.items()):
        print(f"  {topic:40} {name:32} {n}")


for p in sys.argv[1:]:
    try:
        check(p)
    except Exception as e:  # noqa: BLE001 - report any failure with its file
        print(f"check_mcap: {p}: {e!r}", file=sys.stderr)
        sys.exit(1)
