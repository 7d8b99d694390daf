#!/usr/bin/env python3
"""Checks an Encircle record with the standard Python `mcap` reader and `jsonschema`.

    check_record.py validate FOXGLOVE_DIR RECORD...   every message against its channel's schema
    check_record.py killed RECORD                     a record whose writer was killed mid-run
    check_record.py restore RECORD OUT                rewrite RECORD with its index (summary)

Prints one JSON line of figures per record; exits 1, saying what failed and where, if a check
fails. The modules come from PyPI (`pip install mcap jsonschema`).
"""
import json
import os
import sys

import jsonschema
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Chunk
from mcap.writer import Writer, CompressionType

FOXGLOVE = {"foxglove.PosesInFrame": "PosesInFrame.json", "foxglove.PoseInFrame": "PoseInFrame.json"}


def fail(msg):
    print(f"check_record: {msg}", file=sys.stderr)
    sys.exit(1)


def messages(path):
    """Every (schema, channel, message) of the file, in file order, through the reader a user's
    tool would use (the index when there is one, else a linear read)."""
    with open(path, "rb") as f:
        yield from make_reader(f).iter_messages(log_time_order=False)


def check_order(path, msgs):
    last = 0
    for k, (_, ch, m) in enumerate(msgs):
        if m.log_time < last:
            fail(f"{path}: message {k} ({ch.topic}) logged at {m.log_time} ns, before the previous one's {last} ns")
        last = m.log_time


def validate(foxglove_dir, path):
    official = {}
    for name, file in FOXGLOVE.items():
        with open(os.path.join(foxglove_dir, file), "rb") as f:
            official[name] = f.read()
    validators, failures, counts = {}, [], {}
    msgs = list(messages(path))
    check_order(path, msgs)
    for schema, ch, m in msgs:
        if schema is None or schema.encoding != "jsonschema":
            fail(f"{path}: channel {ch.topic} has no JSON schema")
        if schema.id not in validators:
            doc = json.loads(schema.data)
            if "required" not in doc:
                fail(f"{path}: the schema {schema.name} of {ch.topic} lists no required fields")
            if schema.name in official and schema.data != official[schema.name]:
                fail(f"{path}: {ch.topic}'s schema is not Foxglove's official {schema.name}")
            cls = jsonschema.validators.validator_for(doc)
            cls.check_schema(doc)
            validators[schema.id] = cls(doc)
        data = json.loads(m.data)
        errors = list(validators[schema.id].iter_errors(data))
        counts[ch.topic.split("/")[1]] = counts.get(ch.topic.split("/")[1], 0) + 1
        if errors:
            e = errors[0]
            failures.append(f"{ch.topic} at {m.log_time} ns: {'/'.join(map(str, e.absolute_path))}: {e.message}")
    topics = {ch.topic for _, ch, _ in msgs}
    if "/summary" not in topics:
        fail(f"{path}: no /summary")
    print(json.dumps({"record": path, "messages": len(msgs), "invalid": len(failures), "by_channel": counts}))
    if failures:
        fail(f"{path}: {len(failures)} messages fail their channel's schema, first: " + "; ".join(failures[:5]))


def killed(path):
    # A stream reader reads to the file's end without an exception.
    with open(path, "rb") as f:
        records = list(StreamReader(f, emit_chunks=True).records)
    chunks = sum(isinstance(r, Chunk) for r in records)
    # So does the reader of the file's index, which finds none and reads it through.
    msgs = list(messages(path))
    check_order(path, msgs)
    print(json.dumps({"record": path, "chunks": chunks, "messages": len(msgs),
                      "topics": sorted({ch.topic for _, ch, _ in msgs})[:3]}))


def restore(path, out):
    """The index of a record whose writer was killed: every message rewritten to a new file."""
    with open(path, "rb") as f, open(out, "wb") as g:
        w = Writer(g, compression=CompressionType.ZSTD)
        w.start(profile="", library="encircle check_record.py")
        schemas, channels = {}, {}
        for schema, ch, m in make_reader(f).iter_messages(log_time_order=False):
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if ch.id not in channels:
                channels[ch.id] = w.register_channel(ch.topic, ch.message_encoding, schemas[schema.id], ch.metadata)
            w.add_message(channels[ch.id], m.log_time, m.data, m.publish_time, m.sequence)
        w.finish()
    with open(out, "rb") as g:
        summary = make_reader(g).get_summary()
    n = sum(summary.statistics.channel_message_counts.values())
    print(json.dumps({"record": out, "chunk_indexes": len(summary.chunk_indexes), "messages": n}))


def main(argv):
    if len(argv) >= 3 and argv[0] == "validate":
        for path in argv[2:]:
            validate(argv[1], path)
    elif len(argv) == 2 and argv[0] == "killed":
        killed(argv[1])
    elif len(argv) == 3 and argv[0] == "restore":
        restore(argv[1], argv[2])
    else:
        fail(__doc__)


if __name__ == "__main__":
    main(sys.argv[1:])
