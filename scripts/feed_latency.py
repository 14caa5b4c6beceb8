"""Publish-to-event latency of the daemon's grader feed (docs/FEED.md): the sample published into a
release `haulmon run` at SPEEDUP x real time (30000 = about 10,000 samples/s), one event-stream client on
loopback, segments on (default config). Prints a conservative bound per alert (stream arrival minus the
publisher's spawn plus the event's last sample time / SPEEDUP) and the daemon's own histograms.

    python3 scripts/feed_latency.py 30000      # from the repository root, after cargo build --release
"""
import socket, time, subprocess, sys, os, json, threading, glob, datetime
B=os.environ.get('HAULMON_BIN','target/release/haulmon'); W=os.environ.get('WORK','/tmp/haulmon-feed-latency'); os.system(f'rm -rf {W}; mkdir -p {W}')
speed=float(sys.argv[1])
cfg=f'{W}/c.toml'; open(cfg,'w').write(f'[live]\nservice_prefix="hmlat{os.getpid()}"\nmetrics_addr="127.0.0.1:0"\nhousekeeping_interval_ms=100\n[feed]\nbind="127.0.0.1:0"\n')
d=subprocess.Popen([B,'run','--config',cfg,'--out',f'{W}/out'],stdout=subprocess.DEVNULL,stderr=open(f'{W}/d.err','w'))
while not os.path.exists(f'{W}/out/feed.addr') or not open(f'{W}/out/feed.addr').read().endswith('\n'): time.sleep(0.05)
addr=open(f'{W}/out/feed.addr').read().strip(); host,port=addr.split(':')
got={}
def reader():
    s=socket.create_connection((host,int(port))); s.sendall(f'GET /api/events HTTP/1.1\r\nHost: {addr}\r\n\r\n'.encode())
    buf=b''; kind=None
    s.settimeout(1.0)
    end=time.time()+120
    while time.time()<end:
        try: data=s.recv(65536)
        except socket.timeout: continue
        if not data: return
        now=time.perf_counter(); buf+=data
        *lines, buf = buf.split(b'\n')
        for l in lines:
            if l.startswith(b'event: '): kind=l[7:].decode()
            elif l.startswith(b'data: ') and kind=='alert': got[json.loads(l[6:])['id']]=now
threading.Thread(target=reader,daemon=True).start(); time.sleep(0.3)
logs=sorted(glob.glob('replay-data/*.csv'))
t0=time.perf_counter()
subprocess.run([B,'publish',*logs,'--rate',f'{speed}x','--wait-s','30','--config',cfg],check=True,stdout=subprocess.DEVNULL)
pub_s=time.perf_counter()-t0
time.sleep(1.5)
m=socket.create_connection(open(f'{W}/out/metrics.addr').read().strip().split(':')); 
mh,mp=open(f'{W}/out/metrics.addr').read().strip().split(':')
m=socket.create_connection((mh,int(mp))); m.sendall(b'GET /metrics HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n'); text=b''
while True:
    c=m.recv(65536)
    if not c: break
    text+=c
d.terminate(); d.wait()
ms=lambda t: datetime.datetime.fromisoformat(t.replace('Z','+00:00')).timestamp()*1000
summ=json.load(open(f'{W}/out/summary.json')); first=min(ms(t['first_sample']) for t in summ['trucks'])
rows=sum(t['samples'] for t in summ['trucks'])
lat=[]
for l in open(f'{W}/out/alerts.jsonl'):
    a=json.loads(l)
    if a['id'] in got: lat.append(got[a['id']]-(t0+(ms(a['end'])-first)/1000/speed))
lat.sort()
q=lambda p: lat[min(len(lat)-1,int(p*len(lat)))]*1000
print(f'speedup {speed}x: {rows} samples in {pub_s:.2f} s = {rows/pub_s:.0f} samples/s; {len(lat)} alerts on the stream; bound p50 {q(0.5):.1f} ms p99 {q(0.99):.1f} ms max {lat[-1]*1000:.1f} ms')
def hist(name):
    b=[]
    for line in text.decode().splitlines():
        if line.startswith(name+'_bucket{le="') and '+Inf' not in line:
            le=float(line.split('"')[1]); c=int(line.split()[-1]); b.append((le,c))
    tot=b[-1][1]
    def qq(p):
        for le,c in b:
            if c>=p*tot: return le*1000
    return f'{name}: n={tot} p50<={qq(0.5):.3f} ms p99<={qq(0.99):.3f} ms'
for n in ['haulmon_processing_latency_seconds','haulmon_publish_to_alert_latency_seconds','haulmon_transport_latency_seconds']: print(hist(n))
