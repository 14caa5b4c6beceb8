"""Validate a haulmon recording with the reference `mcap` Python package: CRCs, schemas, message counts.

Usage: python3 tests/check_mcap.py RECORDING.mcap EXPECTED_SAMPLES EXPECTED_ALERTS [JSON_RECORDING.mcap]
                                    [--incidents INCIDENTS.jsonl]
       python3 tests/check_mcap.py --incidents-across INCIDENTS.jsonl RECORDING.mcap...

A protobuf recording is decoded with `mcap-protobuf-support` from the FileDescriptorSets embedded in it; its
`foxglove.Log` schema must be the Foxglove SDK's (`foxglove-schemas-protobuf`), and given JSON_RECORDING (the
same run with `recording.encoding = "json"`), every field of every message must agree with it: exactly for
integers and strings, within the JSON's fixed decimals for numbers. Given `--incidents`, the `/incidents`
messages of each recording must be the file's records exactly: one each, in the file's order, every field
equal (in JSON the message is the line itself), logged at the record's `at_ms`, with one `/incidents/log`
line each in protobuf.

`--incidents-across` is for the daemon's `recording-*.mcap` files, given in the order they were written:
each is read as a stream up to where it ends (a killed daemon's file ends in the middle of a chunk), and
their `/incidents` messages together must be records of the file, each at most once, in the file's order,
every field equal. It prints `{"recorded": N, "lines": M, "missing": [line numbers, 0-based]}`.
Exits non-zero with a message on any problem.
"""
import json
import math
import sys

from mcap.reader import make_reader

STRUTS = ("lf", "rf", "lr", "rr")
# Decimals of the JSON recording's numbers (crates/engine/src/sink/recorder.rs, encode_sample).
JSON_DECIMALS = {"payload_t": 1, "speed_mps": 2, "service_hours_h": 2, "rack_kpa": 1, "pitch_kpa": 1,
                 "roll_kpa": 1, "x_m": 1, "y_m": 1, "z_m": 1, "lat_deg": 7, "lon_deg": 7}
for s in STRUTS:
    JSON_DECIMALS.update({f"{s}_kpa": 1, f"{s}_dfc": 4, f"{s}_dynamic_kpa": 1})


def read(path, log_time_order=True):
    """(schema encodings by name, [(topic, channel metadata, log_time, body as a dict)], metadata names);
    the messages by log time, or as written (`log_time_order=False`)."""
    messages, schemas = [], {}
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None, "no summary section"
        for schema in summary.schemas.values():
            schemas[schema.name] = (schema.encoding, schema.data)
        decoders = {}
        for schema, channel, message in reader.iter_messages(log_time_order=log_time_order):
            messages.append(decoded(decoders, schema, channel, message))
        meta = [m.name for m in reader.iter_metadata()]
    return schemas, messages, meta


def decoded(decoders, schema, channel, message):
    """(topic, channel metadata, message encoding, log_time, body as a dict, the message's bytes)."""
    if channel.message_encoding == "json":
        body = json.loads(message.data)
    else:
        if schema.id not in decoders:
            from mcap_protobuf.decoder import DecoderFactory
            decoders[schema.id] = DecoderFactory().decoder_for(channel.message_encoding, schema)
        body = as_dict(decoders[schema.id](message.data))
    return (channel.topic, channel.metadata, channel.message_encoding, message.log_time, body,
            bytes(message.data))


def read_stream(path, topics):
    """The messages on `topics` of a recording read as a stream, up to where it ends (a killed writer's
    file ends inside a chunk: what comes before, CRC-checked, counts), as `decoded` gives them."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    schemas, channels, decoders, messages = {}, {}, {}, []
    with open(path, "rb") as f:
        try:
            for r in StreamReader(f, validate_crcs=True).records:
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    channels[r.id] = r
                elif isinstance(r, Message) and channels[r.channel_id].topic in topics:
                    channel = channels[r.channel_id]
                    messages.append(decoded(decoders, schemas.get(channel.schema_id), channel, r))
        except Exception:  # noqa: BLE001 - the end of an unfinished file
            pass
    return messages


def as_dict(decoded):
    """A decoded message as the JSON recording's dict: absent optional fields left out, enums by name, the
    timestamp as `time_ms`."""
    if isinstance(decoded, dict):
        return decoded
    body = {}
    for field in decoded.DESCRIPTOR.fields:
        repeated = field.is_repeated if hasattr(field, "is_repeated") else field.label == field.LABEL_REPEATED
        if not repeated and field.has_presence and not decoded.HasField(field.name):
            continue
        value = getattr(decoded, field.name)
        if field.name == "timestamp":
            body["time_ms"] = value.seconds * 1000 + value.nanos // 1_000_000
        elif field.enum_type is not None:
            body[field.name] = field.enum_type.values_by_number[value].name
        elif repeated and field.message_type is not None and field.message_type.GetOptions().map_entry:
            body[field.name] = dict(value)
        elif repeated:
            body[field.name] = [as_dict(v) if field.message_type is not None else v for v in value]
        elif field.message_type is not None:
            body[field.name] = as_dict(value)
        else:
            body[field.name] = value
    return body


def check_protobuf_schemas(schemas):
    from google.protobuf import descriptor_pb2
    for name, (encoding, data) in schemas.items():
        assert encoding == "protobuf", (name, encoding)
        assert name.startswith("foxglove.") or name.startswith("haulmon."), name
        fds = descriptor_pb2.FileDescriptorSet.FromString(data)
        assert any(f"{f.package}.{m.name}" == name for f in fds.file for m in f.message_type), name
    from foxglove_schemas_protobuf.Log_pb2 import Log
    official = descriptor_pb2.FileDescriptorProto()
    Log.DESCRIPTOR.file.CopyToProto(official)
    ours = [f for f in descriptor_pb2.FileDescriptorSet.FromString(schemas["foxglove.Log"][1]).file
            if f.name == official.name]
    assert ours and ours[0].message_type == official.message_type, "foxglove.Log differs from the SDK's"


def close(a, b, decimals):
    if a is None or b is None or (isinstance(a, float) and math.isnan(a)):
        # JSON writes a NaN (a baseline still warming up) as null.
        return (a is None or math.isnan(a)) and (b is None or math.isnan(b))
    return abs(a - b) <= 0.5 * 10 ** -decimals + 1e-6 * abs(b)


def compare(binary, json_run):
    """Every field of the protobuf recording against the JSON one of the same run."""
    samples = [m for m in binary if m[0].endswith("/strut")]
    json_samples = [m for m in json_run if m[0].endswith("/strut")]
    assert len(samples) == len(json_samples), (len(samples), len(json_samples))
    for (topic, _, _, t, body, _), (jtopic, _, _, jt, jbody, _) in zip(samples, json_samples):
        assert (topic, t) == (jtopic, jt), (topic, t, jtopic, jt)
        assert body["time_ms"] == jbody["time_ms"], (body, jbody)
        assert body["load_state"].lower() == jbody["load_state"], (body["load_state"], jbody["load_state"])
        assert body.get("gear", 0) == jbody["gear"], (body, jbody)
        fields = set(jbody) - {"time_ms", "load_state", "gear"}
        extra = {k for k in body if k in JSON_DECIMALS and body[k] is not None} - fields
        assert not extra, f"fields only in protobuf: {extra}"
        for k in fields:
            assert close(body.get(k), jbody[k], JSON_DECIMALS[k]), (topic, t, k, body.get(k), jbody[k])
    records = [m[4] for m in binary if m[0] == "/alerts/record"]
    logs = [m for m in binary if m[0] == "/alerts"]
    json_alerts = [m[4] for m in json_run if m[0] == "/alerts"]
    assert len(records) == len(json_alerts) == len(logs), (len(records), len(json_alerts), len(logs))
    for rec, log, alert in zip(records, logs, json_alerts):
        assert alert["id"] in log[4]["message"] and log[4]["name"] == alert["truck"], (log, alert)
        for k, v in alert.items():
            if k == "position":
                for pk, pv in (v or {}).items():
                    assert close(rec.get(pk), pv, 9), (k, pk, rec, v)
            elif isinstance(v, float):
                assert close(rec.get(k), v, 9), (k, rec.get(k), v)
            elif isinstance(v, int):
                assert int(rec.get(k, 0)) == v, (k, rec.get(k), v)
            else:
                assert rec.get(k) == v, (k, rec.get(k), v)
    return len(samples)


def same_record(body, record, where):
    """A decoded haulmon.Incident (as a dict) is the incidents.jsonl record: every field of the record
    equal (doubles exactly: both are the record's value), and nothing else but the empty lists that the
    record leaves out."""
    for k, v in record.items():
        assert k in body, f"{where}: field {k!r} of the record is not in the message"
        if isinstance(v, dict) and k == "evidence":
            same_record(body[k], v, f"{where}.evidence")
        else:
            assert body[k] == v and type(body[k]) is type(v), (where, k, body[k], v)
    for k, v in body.items():
        assert k in record or v in ([], {}), (where, "only in the message", k, v)


def incident_messages(messages):
    """The /incidents messages as (log_time, record as a dict, bytes), checked against their /incidents/log
    lines (protobuf: one each, in the same order, at the same time, naming the record)."""
    records, logs = [], []
    for topic, _, encoding, log_time, body, data in messages:
        if topic == "/incidents":
            if encoding == "protobuf":
                body = dict(body)
                assert body.pop("time_ms") == body["at_ms"], body
            records.append((encoding, log_time, body, data))
        elif topic == "/incidents/log":
            logs.append((log_time, body))
    if any(enc == "protobuf" for enc, *_ in records):
        assert len(logs) == len(records), (len(logs), len(records))
        for (_, t, body, _), (lt, log) in zip(records, logs):
            assert lt == t and f"[{body['id']} #{body['seq']}]" in log["message"], (body["id"], log)
    else:
        assert not logs, "/incidents/log in a JSON recording"
    return records


def check_incident(message, line, where):
    encoding, log_time, body, data = message
    record = json.loads(line)
    assert log_time == record["at_ms"] * 1_000_000, (where, log_time, record["at_ms"])
    if encoding == "json":
        assert data == line.encode(), (where, data, line)
    else:
        same_record(body, record, where)


def check_incidents(messages, path):
    """The /incidents messages are the lines of incidents.jsonl at `path`, one each, in order."""
    with open(path) as f:
        lines = f.read().splitlines()
    records = incident_messages(messages)
    assert len(records) == len(lines), f"{len(records)} incident messages, {len(lines)} records in {path}"
    for i, (m, line) in enumerate(zip(records, lines)):
        check_incident(m, line, f"record {i}")
    return len(records)


def across(path, recordings):
    """The daemon's recordings against its incidents.jsonl: each recorded record is a line of the file,
    once, in the file's order."""
    with open(path) as f:
        lines = f.read().splitlines()
    at = {}
    for i, line in enumerate(lines):
        record = json.loads(line)
        key = (record["id"], record["seq"])
        assert key not in at, f"{key} twice in {path}"
        at[key] = i
    previous, seen = -1, set()
    for rec in recordings:
        for m in incident_messages(read_stream(rec, ("/incidents", "/incidents/log"))):
            body = m[2]
            key = (body["id"], body["seq"])
            assert key in at, f"{rec}: {key} is not in {path}"
            assert key not in seen, f"{rec}: {key} recorded twice"
            seen.add(key)
            i = at[key]
            assert i > previous, f"{rec}: {key} (line {i}) recorded after line {previous}"
            previous = i
            check_incident(m, lines[i], f"{rec}: {key}")
    missing = [at[k] for k in at if k not in seen]
    print(json.dumps({"recorded": len(seen), "lines": len(lines), "missing": sorted(missing)}))
    return 0


def main() -> int:
    if sys.argv[1] == "--incidents-across":
        return across(sys.argv[2], sys.argv[3:])
    incidents = None
    if "--incidents" in sys.argv:
        at = sys.argv.index("--incidents")
        incidents = sys.argv[at + 1]
        del sys.argv[at:at + 2]
    path, want_samples, want_alerts = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    schemas, messages, meta = read(path)
    protobuf = any(enc == "protobuf" for enc, _ in schemas.values())
    if protobuf:
        check_protobuf_schemas(schemas)
    else:
        for encoding, data in schemas.values():
            assert encoding == "jsonschema", encoding
            json.loads(data)
    samples = alerts = 0
    for topic, metadata, encoding, log_time, body, _ in messages:
        assert encoding == ("protobuf" if protobuf else "json"), encoding
        if topic in ("/incidents", "/incidents/log"):
            assert protobuf or topic == "/incidents", topic
        elif topic == "/alerts":
            alerts += 1
            assert body["message"] if protobuf else (body["id"] and body["kind"]), body
        elif topic == "/alerts/record":
            assert protobuf and body["id"] and body["kind"], body
        else:
            assert topic == f"/truck/{metadata['truck']}/strut", topic
            assert float(metadata["max_static_tire_load_kn"]) > 0, metadata
            assert log_time == body["time_ms"] * 1_000_000
            assert body["load_state"].lower() in ("loaded", "empty"), body
            for strut in STRUTS:
                assert body[f"{strut}_kpa"] >= 0 and f"{strut}_dfc" in body, body
            samples += 1
    assert meta.count("haulmon.run_summary") == 1, "run summary metadata missing"
    if (samples, alerts) != (want_samples, want_alerts):
        print(f"expected {want_samples} samples and {want_alerts} alerts, found {samples} and {alerts}")
        return 1
    if len(sys.argv) > 4:
        _, json_messages, _ = read(sys.argv[4])
        compared = compare(messages, json_messages)
        print(f"every field of {compared} samples and {alerts} alerts agrees with the JSON recording")
    if incidents is not None:
        # In the order written: a record's time is that of its change, and incidents.jsonl is in the
        # order the changes were made, not sorted by time.
        n = check_incidents(read(path, log_time_order=False)[1], incidents)
        if len(sys.argv) > 4:
            check_incidents(read(sys.argv[4], log_time_order=False)[1], incidents)
        print(f"{n} incident records, each the same as in {incidents}, in its order")
    print(f"ok: {samples} samples, {alerts} alerts, CRCs valid, {'protobuf' if protobuf else 'json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
