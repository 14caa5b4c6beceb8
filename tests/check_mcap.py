"""Validate a haulmon recording with the reference `mcap` Python package: CRCs, schemas, message counts.

Usage: python3 tests/check_mcap.py RECORDING.mcap EXPECTED_SAMPLES EXPECTED_ALERTS
Exits non-zero with a message on any problem.
"""
import json
import sys

from mcap.reader import make_reader


def main() -> int:
    path, want_samples, want_alerts = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    samples = alerts = 0
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None, "no summary section"
        for schema in summary.schemas.values():
            assert schema.encoding == "jsonschema", schema.encoding
            json.loads(schema.data)
        for schema, channel, message in reader.iter_messages():
            body = json.loads(message.data)
            if channel.topic == "/alerts":
                alerts += 1
                assert body["id"] and body["kind"], body
            else:
                assert channel.topic == f"/truck/{channel.metadata['truck']}/strut", channel.topic
                assert float(channel.metadata["max_static_tire_load_kn"]) > 0, channel.metadata
                assert message.log_time == body["time_ms"] * 1_000_000
                assert body["load_state"] in ("loaded", "empty"), body
                for strut in ("lf", "rf", "lr", "rr"):
                    assert body[f"{strut}_kpa"] >= 0 and f"{strut}_dfc" in body, body
                samples += 1
        meta = [m for m in reader.iter_metadata() if m.name == "haulmon.run_summary"]
        assert len(meta) == 1, "run summary metadata missing"
    if (samples, alerts) != (want_samples, want_alerts):
        print(f"expected {want_samples} samples and {want_alerts} alerts, found {samples} and {alerts}")
        return 1
    print(f"ok: {samples} samples, {alerts} alerts, CRCs valid")
    return 0


if __name__ == "__main__":
    sys.exit(main())
