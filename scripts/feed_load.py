"""Load on the feed's server: `sse` opens 1000 event streams, `idle` 3000 connections that send nothing,
`half` 3000 that send half a request head; prints the server's threads and RSS and how a normal request
fares meanwhile. Start `haulmon serve` (release, `ulimit -n 20000`) first; then

    python3 scripts/feed_load.py 127.0.0.1:PORT PID sse|idle|half
"""
import socket, time, subprocess, sys, os, resource
resource.setrlimit(resource.RLIMIT_NOFILE, (20000, 20000))
addr = sys.argv[1]; pid = int(sys.argv[2]); mode = sys.argv[3]
host, port = addr.split(':'); port = int(port)
def status():
    d = {}
    for l in open(f'/proc/{pid}/status'):
        k, v = l.split(':', 1)
        if k in ('Threads', 'VmRSS'): d[k] = v.strip()
    return d
def timed_get():
    t = time.perf_counter()
    s = socket.create_connection((host, port)); s.settimeout(20)
    s.sendall(f'GET /api/orders HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n'.encode())
    head = s.recv(64); s.close()
    return head.split()[1].decode(), (time.perf_counter() - t) * 1000
print('before', status(), flush=True)
if mode == 'sse':
    socks = []
    for i in range(1000):
        s = socket.create_connection((host, port)); s.settimeout(30)
        s.sendall(f'GET /api/events HTTP/1.1\r\nHost: {addr}\r\n\r\n'.encode())
        socks.append(s)
    got = 0
    for s in socks:
        data = b''
        while b'event: orders' not in data:
            data += s.recv(65536)
        got += 1
    print('sse streams open and primed:', got, status(), flush=True)
    print('normal request while 1000 streams:', timed_get(), flush=True)
    # an ack: every stream should get the new order list
    for s in socks: s.close()
else:
    socks = []
    for i in range(3000):
        s = socket.create_connection((host, port))
        if mode == 'half': s.sendall(f'GET /api/orders HTTP/1.1\r\nHost: {addr}\r\nX-Slow: '.encode())
        socks.append(s)
    t_flood = time.perf_counter()
    time.sleep(0.5)
    print(f'3000 {mode} connections:', status(), flush=True)
    r = [timed_get() for _ in range(5)]
    print('normal requests meanwhile:', r, flush=True)
    t0 = t_flood
    while True:
        code, ms = timed_get()
        if code == '200': break
        time.sleep(0.05)
    print(f'first 200 after {(time.perf_counter()-t0)*1000:.0f} ms (header timeout 10 s, counted from the flood)', flush=True)
    for s in socks: s.close()
print('after', status(), flush=True)
