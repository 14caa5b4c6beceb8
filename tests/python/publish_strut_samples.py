"""A third-party publisher for `haulmon run`, in Python with the PyPI package `iceoryx2`.

It mirrors haulmon's wire types with ctypes (docs/LIVE.md gives the layout) and sends one truck's samples:
a quiet minute, then 20 s racked past the +/-8,500 kPa limit, then a quiet minute, plus one impossible
sample (negative strut pressure) that the daemon must reject. It also subscribes to the daemon's alerts
service and prints the kinds of the alerts it receives. The end-to-end test in tests/cli/live.rs runs it;
it also serves as an example for gateways and alert consumers written in other languages.

Prints two lines: the number of samples sent in batches the daemon should take, then the alert kinds
received (comma-separated).

With `hostile` it then sends what a broken or hostile publisher might, which the daemon must refuse without
a wrong counter: a batch whose sequence number repeats, one at u64::MAX, one whose sample count goes back
(all three refused whole), then a correct batch holding one sample stamped at i64::MAX (rejected as
`time_jump`) and a correct batch with the truck's next real sample (accepted).

usage: publish_strut_samples.py SERVICE_PREFIX SITE TRUCK_INDEX [hostile]
"""

import ctypes
import json
import sys
import time

import iceoryx2 as iox2


class StrutSample(ctypes.Structure):
    """haulmon::StrutSample, 72 bytes, #[repr(C)]."""

    _fields_ = [
        ("time_ms", ctypes.c_int64),
        ("service_hours_h", ctypes.c_double),
        ("pos_a", ctypes.c_double),
        ("pos_b", ctypes.c_double),
        ("pos_c", ctypes.c_double),
        ("strut_kpa", ctypes.c_float * 4),
        ("speed_mps", ctypes.c_float),
        ("payload_t", ctypes.c_float),
        ("truck", ctypes.c_uint32),
        ("gear", ctypes.c_int8),
        ("load_state", ctypes.c_uint8),
        ("position_kind", ctypes.c_uint8),
        ("_reserved", ctypes.c_uint8),
    ]

    @staticmethod
    def type_name() -> str:
        return "haulmon::StrutSample"


class BatchHeader(ctypes.Structure):
    """haulmon::BatchHeader, 24 bytes, #[repr(C)]."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("samples_before", ctypes.c_uint64),
        ("sent_unix_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "haulmon::BatchHeader"


assert ctypes.sizeof(StrutSample) == 72 and ctypes.sizeof(BatchHeader) == 24

NAN = float("nan")
T0_MS = 1_561_939_200_000  # 2019-07-01T00:00:00Z


def samples(truck: int):
    out = []
    for i in range(140):
        racked = 60 <= i < 80
        # rack = (LF + RR) - (RF + LR): 12,000 kPa while racked, 0 otherwise.
        lf, rf, lr, rr = (9000.0, 3000.0, 3000.0, 9000.0) if racked else (6000.0,) * 4
        out.append(
            StrutSample(
                time_ms=T0_MS + i * 1000,
                service_hours_h=12_000.0 + i / 3600.0,
                pos_a=NAN,
                pos_b=NAN,
                pos_c=NAN,
                strut_kpa=(ctypes.c_float * 4)(lf, rf, lr, rr),
                speed_mps=8.0,
                payload_t=200.0,
                truck=truck,
                gear=2,
                load_state=1,
                position_kind=0,
                _reserved=0,
            )
        )
    # An impossible sample the daemon must reject (and keep in rejected.csv).
    bad = StrutSample.from_buffer_copy(out[-1])
    bad.time_ms += 1000
    bad.strut_kpa[0] = -50.0
    out.append(bad)
    return out


def main() -> None:
    prefix, site, truck = sys.argv[1], sys.argv[2], int(sys.argv[3])
    iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
    node = iox2.NodeBuilder.new().create(iox2.ServiceType.Ipc)
    service = (
        node.service_builder(iox2.ServiceName.new(f"{prefix}/{site}/samples"))
        .publish_subscribe(iox2.Slice[StrutSample])
        .user_header(BatchHeader)
        .open()
    )
    publisher = service.publisher_builder().initial_max_slice_len(64).create()
    notifier = (
        node.service_builder(iox2.ServiceName.new(f"{prefix}/{site}/samples/wake"))
        .event()
        .open_or_create()
        .notifier_builder()
        .create()
    )
    # Subscribe to alerts before sending: a subscriber only sees what is published after it connects.
    alerts = (
        node.service_builder(iox2.ServiceName.new(f"{prefix}/{site}/alerts"))
        .publish_subscribe(iox2.Slice[ctypes.c_uint8])
        .open()
        .subscriber_builder()
        .create()
    )
    def send(seq: int, samples_before: int, chunk) -> None:
        sample = publisher.loan_slice_uninit(len(chunk))
        header = sample.user_header().contents
        header.seq = seq
        header.samples_before = samples_before
        header.sent_unix_ns = time.time_ns()
        payload = sample.payload()
        for i, s in enumerate(chunk):
            payload[i] = s
        sample.assume_init().send()
        notifier.notify()

    data = samples(truck)
    sent = 0
    seq = 0
    for start in range(0, len(data), 50):
        chunk = data[start : start + 50]
        send(seq, sent, chunk)
        seq += 1
        sent += len(chunk)
    if len(sys.argv) > 4 and sys.argv[4] == "hostile":
        later = StrutSample.from_buffer_copy(data[-2])
        later.time_ms += 2000
        send(seq - 1, sent, [later])  # repeats the last sequence number
        send(2**64 - 1, sent, [later])  # nothing could follow it
        send(seq, 0, [later])  # the sample count goes back
        future = StrutSample.from_buffer_copy(later)
        future.time_ms = 2**63 - 1
        send(seq, sent, [future])  # a correct header, a broken clock
        seq += 1
        sent += 1
        send(seq, sent, [later])  # the truck's next real sample
        seq += 1
        sent += 1
    # The rack event closes when the pressures fall back (sample 80); its alert arrives within moments.
    # Waiting for it also keeps this publisher alive until the daemon has taken every batch (a publisher
    # that goes away takes undelivered batches with it; haulmon publish waits for the daemon's receipt).
    kinds = []
    deadline = time.time() + 20.0
    while time.time() < deadline and "rack" not in kinds:
        sample = alerts.receive()
        if sample is None:
            time.sleep(0.01)
            continue
        line = bytes(sample.payload().as_memory_view())
        kinds.append(json.loads(line)["kind"])
    time.sleep(0.5)
    print(sent)
    print(",".join(kinds))


if __name__ == "__main__":
    main()
