"""Clients that do not read, against the feed's server (docs/FEED.md, "Limits under load"), for
`haulmon serve` on the sample's replay or for the daemon (`haulmon run`) fed by `haulmon publish`:

    python3 scripts/feed_slow_clients.py serve|run resume|slow|slots    # from the repository root

Each starts a server and fills its history with 10,000 alerts. `resume`: 200 event streams that resume
(Last-Event-ID) from the oldest held event and never read (peak RSS over 5 s). `slow`: 100 fresh
streams that read 4 KB/s while a burst of BURST (default 5,000) alerts and then about 200 alerts/s
arrive (peak RSS over SECONDS_SLOW, default 12 s). RSS is the server's VmRSS above the idle server's,
with the history held.

`slots`: max_connections = 20 taken by 10 connections that pipeline large requests (/api/alerts,
5,000 a page) and never read, 5 that pipeline small ones (/api/roads.geojson) and never read, and 5
event streams that never read (resuming from the oldest of the 10,000 held alerts: each has megabytes
to send); prints how long until a new client gets 200, how many of the 20 the server still holds (its
open sockets) after 5, 15, 31 and 60 s, and when it holds none (write_timeout_s, header_timeout_s at
their defaults, 10 s). For `run`, then 20 connections that pipeline /metrics and never read, on the
metrics listener (the same server and [feed] limits).

HAULMON_BIN picks the build (default target/release/haulmon), WORK the scratch folder.
"""
import glob, os, resource, socket, subprocess, sys, threading, time

B = os.environ.get('HAULMON_BIN', 'target/release/haulmon')
W = os.environ.get('WORK', '/tmp/haulmon-slow-clients')
BURST = int(os.environ.get('BURST', '5000'))
resource.setrlimit(resource.RLIMIT_NOFILE, (20000, 20000))
which, mode = sys.argv[1], sys.argv[2]
os.system(f'rm -rf {W}; mkdir -p {W}')
feed_cfg = '[feed]\nbind = "127.0.0.1:0"\n' + ('max_connections = 20\n' if mode == 'slots' else '')
cfg = f'{W}/c.toml'
open(cfg, 'w').write(
    f'[live]\nservice_prefix = "hmslow{os.getpid()}"\nmetrics_addr = "127.0.0.1:0"\n'
    f'[segments]\ngrading_g_n0_m3 = 300e-6\n{feed_cfg}')


def wait_file(path):
    while not os.path.exists(path) or not open(path).read().endswith('\n'):
        time.sleep(0.05)
    return open(path).read().strip()


# The server, and how alerts reach it.
if which == 'serve':
    subprocess.run([B, 'replay', *sorted(glob.glob('replay-data/*.csv')), '--config', cfg, '--out',
                    f'{W}/out', '--orders', f'{W}/orders.sqlite', '--json'], check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sample = [l for l in open(f'{W}/out/alerts.jsonl')]
    srv = subprocess.Popen([B, 'serve', '--out', f'{W}/out', '--orders', f'{W}/orders.sqlite',
                            '--config', cfg, '--bind', '127.0.0.1:0'], stdout=subprocess.PIPE)
    addr = srv.stdout.readline().decode().strip().removeprefix('listening on http://').rstrip('/')

    def alerts(n):
        with open(f'{W}/out/alerts.jsonl', 'a') as f:
            f.writelines(sample[i % len(sample)] for i in range(n))
else:
    srv = subprocess.Popen([B, 'run', '--config', cfg, '--out', f'{W}/out'],
                           stdout=subprocess.DEVNULL, stderr=open(f'{W}/d.err', 'w'))
    addr = wait_file(f'{W}/out/feed.addr')
    day = [0]

    def alerts(n, per_s=None):
        # gen-log's statistical logs: about 1 alert per 75 rows, 3 trucks, 12 h a day (about 1,100
        # alerts a day); days follow each other so that the daemon takes every row. per_s: alerts a
        # second (the publisher's rate in rows), else as fast as the daemon takes them.
        days = max(1, -(-n // 1000))
        start = time.strftime('%Y-%m-%d', time.gmtime(1561939200 + 86400 * day[0]))
        day[0] += days
        logs = f'{W}/logs{day[0]}'
        subprocess.run([B, 'gen-log', '--out', logs, '--trucks', '3', '--days', str(days),
                        '--start', start, '--seed', str(day[0])], check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        rate = f'{per_s * 75}/s' if per_s else 'max'
        subprocess.run([B, 'publish', *sorted(glob.glob(f'{logs}/*.csv')), '--rate', rate,
                        '--config', cfg, '--wait-s', '60'], check=True, stdout=subprocess.DEVNULL)
host, port = addr.split(':')
port = int(port)
pid = srv.pid


def rss_mb():
    for l in open(f'/proc/{pid}/status'):
        if l.startswith('VmRSS:'):
            return int(l.split()[1]) / 1024


def connect():
    s = socket.create_connection((host, port))
    s.settimeout(30)
    return s


def stream(last_id=None):
    s = connect()
    resume = f'Last-Event-ID: {last_id}\r\n' if last_id else ''
    s.sendall(f'GET /api/events HTTP/1.1\r\nHost: {addr}\r\n{resume}\r\n'.encode())
    return s


def newest():
    """(epoch, N) of the last event published: the id of a fresh stream's order list."""
    s = stream()
    data = b''
    while b'event: orders' not in data:
        data += s.recv(65536)
    s.close()
    line = [l for l in data.decode().splitlines() if l.startswith('id: ')][0]
    epoch, n = line[4:].split('-')
    return epoch, int(n)


def fill(n):
    """Publish n alerts and wait until the feed has them."""
    _, before = newest()
    alerts(n)
    deadline = time.time() + 120
    while newest()[1] < before + n * 0.95 and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(1.0)


def peak(seconds, also=None):
    top, t = 0.0, time.time()
    while time.time() - t < seconds:
        top = max(top, rss_mb())
        if also:
            also()
        time.sleep(0.1)
    return top


def sockets():
    """The server's open sockets (its listeners and the order watcher's included)."""
    n = 0
    for fd in os.listdir(f'/proc/{pid}/fd'):
        try:
            n += os.readlink(f'/proc/{pid}/fd/{fd}').startswith('socket:')
        except OSError:
            pass
    return n


print(f'{which} ({B}), pid {pid}, on {addr}: idle {rss_mb():.1f} MB', flush=True)
fill(10000)
epoch, n = newest()
idle = rss_mb()
print(f'history: event {n} published, 10,000 held; idle with it {idle:.1f} MB', flush=True)

if mode == 'resume':
    oldest = f'{epoch}-{n - 10000}'
    socks = [stream(oldest) for _ in range(200)]
    top = peak(5)
    print(f'200 streams resuming from {oldest}, never reading: peak {top:.1f} MB '
          f'(+{top - idle:.1f} MB)', flush=True)
elif mode == 'slow':
    slow = [stream() for _ in range(100)]
    for s in slow:
        data = b''
        while b'event: orders' not in data:
            data += s.recv(65536)
        s.setblocking(False)
    got = [0]
    stop = threading.Event()

    def reader():
        # 1 KB per stream every 250 ms: 4 KB/s each.
        while not stop.is_set():
            for s in slow:
                try:
                    got[0] += len(s.recv(1024))
                except BlockingIOError:
                    pass
            time.sleep(0.25)

    def writer():
        alerts(BURST)
        if which == 'run':
            alerts(2400, per_s=200)  # a publisher at about 200 alerts/s, for about 12 s
        while not stop.is_set():
            t = time.time()
            alerts(200)
            time.sleep(max(0.0, 1 - (time.time() - t)))

    threads = [threading.Thread(target=reader), threading.Thread(target=writer)]
    for t in threads:
        t.start()
    top = peak(float(os.environ.get('SECONDS_SLOW', '12')))
    stop.set()
    for t in threads:
        t.join()
    print(f'100 streams reading 4 KB/s, a burst of {BURST} alerts then 200/s: peak {top:.1f} MB '
          f'(+{top - idle:.1f} MB above {idle:.1f}); the streams read {got[0] / 1e6:.1f} MB', flush=True)
elif mode == 'slots':
    def slots(where, at, clients):
        """Open `clients` (a list of makers of a socket that never reads) at `at`; report how the
        server holds them and when a new client is served again."""
        h, p = at.split(':')
        probe = f'GET {"/metrics" if where == "metrics" else "/api/roads.geojson"} HTTP/1.1\r\n' \
                f'Host: {at}\r\nConnection: close\r\n\r\n'.encode()

        def get():
            s = socket.create_connection((h, int(p)))
            s.settimeout(5)
            s.sendall(probe)
            try:
                head = s.recv(64)
            except OSError:
                head = b''
            s.close()
            return head.split()[1].decode() if len(head.split()) > 1 else 'none'

        time.sleep(1.0)  # the server closes the probes' sockets
        base = sockets()
        held = [make(h, int(p), at) for make in clients]
        t0 = time.time()
        time.sleep(0.1)
        print(f'{where}: {len(held)} clients that never read; a new client gets {get()}', flush=True)
        first = freed = None
        marks = [5, 15, 31, 60]
        while marks:
            if first is None and get() == '200':
                first = time.time() - t0
            if freed is None and sockets() - base <= 0:
                freed = time.time() - t0
            if time.time() - t0 >= marks[0]:
                print(f'  after {marks.pop(0)} s: the server holds {sockets() - base} of them, a new '
                      f'client gets {get()}', flush=True)
            time.sleep(0.2)
        print(f'  first 200 after {first:.1f} s' if first is not None else '  no 200 within 60 s',
              f'; all freed after {freed:.1f} s' if freed is not None else '; not all freed in 60 s',
              flush=True)
        for s in held:
            s.close()
        time.sleep(1.5)

    def pipeliner(path, times=2000):
        def make(h, p, at):
            s = socket.create_connection((h, p))
            s.setblocking(False)
            try:
                # As much as the socket takes: a pipeline never read.
                s.send(f'GET {path} HTTP/1.1\r\nHost: {at}\r\n\r\n'.encode() * times)
            except BlockingIOError:
                pass
            return s
        return make

    def unread_stream(h, p, at):
        return stream(f'{epoch}-{n - 10000}')

    slots('feed', addr, [pipeliner('/api/alerts?since=0&limit=5000')] * 10
          + [pipeliner("/api/roads.geojson")] * 5 + [unread_stream] * 5)
    if which == 'run':
        slots('metrics', wait_file(f'{W}/out/metrics.addr'), [pipeliner('/metrics')] * 20)
srv.terminate()
srv.wait()
