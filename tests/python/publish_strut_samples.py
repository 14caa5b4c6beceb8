"""A third-party publisher for `haulmon run`, in Python with the PyPI package `iceoryx2`.

It mirrors haulmon's wire types with ctypes (docs/LIVE.md gives the layout) and sends one truck's samples:
a quiet minute, then 20 s racked past the +/-8,500 kPa limit, then a quiet minute, plus one impossible
sample (negative strut pressure) that the daemon must reject. It also subscribes to the daemon's alerts
service and prints the kinds of the alerts it receives. The end-to-end test in tests/cli/live.rs runs it;
it also serves as an example for gateways and alert consumers written in other languages.

It follows the delivery protocol of docs/LIVE.md ("Delivery"): a stable publisher id in every header, an
empty batch 0 as its hello (the daemon's receipt says where its journal has this publisher's stream, and
the numbering continues there), every batch kept until a receipt confirms it, a resend from the batch a
receipt names when it asks for one, and no exit before every sample is confirmed.

Prints two lines: the number of samples sent in batches the daemon should take, then the alert kinds
received (comma-separated).

With `hostile` it then sends what a broken or hostile publisher might, which the daemon must refuse without
a wrong counter: a batch whose sequence number repeats, one at u64::MAX, one whose sample count goes back
(all three refused whole), then correct batches holding one sample stamped at i64::MAX (rejected as out of
range: no plausible year), one in 2149 (rejected as `time_jump`: far ahead of the truck) and the truck's
next real sample (accepted).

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
    """haulmon::BatchHeader, 48 bytes, #[repr(C)]."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("samples_before", ctypes.c_uint64),
        ("sent_unix_ns", ctypes.c_uint64),
        ("publisher_id", ctypes.c_uint64),
        ("oldest_kept_seq", ctypes.c_uint64),
        ("flags", ctypes.c_uint64),  # 1 = END_OF_STREAM; this example's stream goes on
    ]

    @staticmethod
    def type_name() -> str:
        return "haulmon::BatchHeader"


class Progress(ctypes.Structure):
    """haulmon::Progress, 40 bytes, #[repr(C)]: the daemon's receipt."""

    _fields_ = [
        ("publisher_hi", ctypes.c_uint64),
        ("publisher_lo", ctypes.c_uint64),
        ("samples_through", ctypes.c_uint64),
        ("next_seq", ctypes.c_uint64),
        ("resend", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "haulmon::Progress"


assert ctypes.sizeof(StrutSample) == 72 and ctypes.sizeof(BatchHeader) == 48
assert ctypes.sizeof(Progress) == 40

# This publisher's stable identity: the daemon knows it by this number across restarts of either side.
PUBLISHER_ID = 4242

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
    receipts = (
        node.service_builder(iox2.ServiceName.new(f"{prefix}/{site}/progress"))
        .publish_subscribe(Progress)
        .open()
        .subscriber_builder()
        .create()
    )
    kept = {}  # seq -> (samples_before, samples): sent, not yet confirmed

    def send(seq: int, samples_before: int, chunk) -> None:
        sample = publisher.loan_slice_uninit(len(chunk))
        header = sample.user_header().contents
        header.seq = seq
        header.samples_before = samples_before
        header.sent_unix_ns = time.time_ns()
        header.publisher_id = PUBLISHER_ID
        header.oldest_kept_seq = min([seq] + list(kept))
        header.flags = 0
        payload = sample.payload()
        for i, s in enumerate(chunk):
            payload[i] = s
        sample.assume_init().send()
        notifier.notify()

    def send_kept(seq: int, samples_before: int, chunk) -> None:
        kept[seq] = (samples_before, chunk)
        send(seq, samples_before, chunk)

    def follow_receipts():
        """Forget what the receipts confirm, resend when asked; the latest receipt, or None."""
        latest = None
        while True:
            sample = receipts.receive()
            if sample is None:
                return latest
            r = sample.payload().contents
            if r.publisher_hi != 0 or r.publisher_lo != PUBLISHER_ID:
                continue
            latest = (r.samples_through, r.next_seq)
            for seq in [q for q in kept if q < r.next_seq]:
                del kept[seq]
            if r.resend:
                for seq in sorted(q for q in kept if q >= r.next_seq):
                    send(seq, *kept[seq])

    # Hello: an empty batch 0, until the daemon says how far its journal has this publisher.
    deadline = time.time() + 20.0
    known = None
    while known is None and time.time() < deadline:
        send(0, 0, [])
        time.sleep(0.2)
        known = follow_receipts()
    if known is None:
        sys.exit("no receipt from the daemon")
    sent, seq = known[0], max(known[1], 1)

    data = samples(truck)
    for start in range(0, len(data), 50):
        chunk = data[start : start + 50]
        send_kept(seq, sent, chunk)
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
        send_kept(seq, sent, [future])  # a correct header, a clock beyond any plausible year
        seq += 1
        sent += 1
        ahead = StrutSample.from_buffer_copy(later)
        ahead.time_ms = 5_680_000_000_000  # 2149: plausible, but far ahead of this truck
        send_kept(seq, sent, [ahead])
        seq += 1
        sent += 1
        send_kept(seq, sent, [later])  # the truck's next real sample
        seq += 1
        sent += 1
    # Stay until the daemon confirms every sample journaled: a publisher that goes away takes the
    # batches the daemon has not taken yet with it.
    confirmed = known[0]
    while confirmed < sent and time.time() < deadline:
        latest = follow_receipts()
        if latest is not None:
            confirmed = max(confirmed, latest[0])
        time.sleep(0.01)
    if confirmed < sent:
        sys.exit(f"the daemon confirmed {confirmed} of {sent} samples")
    # The rack event closes when the pressures fall back (sample 80); its alert arrives within moments.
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
