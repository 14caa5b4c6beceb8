//! The dashboard's series routes on a month (#36: "the series routes answer a month's segment or
//! truck in under 100 ms on the 2-core machine"): a minutes.jsonl of 31 days of 15 trucks, each
//! minute on six of 100 segments, served by `haulmon serve` from the release build, asked over HTTP on
//! loopback as the dashboard asks.
//!
//! Run: `cargo build --release && cargo bench --bench series_month`. Prints the file's size, the
//! feed's first read of it (the first request after a start waits for it), and for a truck and the
//! busiest segment the median and the slowest of 21 answers at 600 buckets (the page's width) and at
//! 5,000 (the most a request may ask), wall time as the client sees it.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const TRUCKS: usize = 15;
const DAYS: i64 = 31;
const SEGMENTS: u32 = 100;
const START_MS: i64 = 1_561_939_200_000; // 2019-07-01T00:00:00Z

fn write_month(out: &Path) -> u64 {
    let mut f = std::io::BufWriter::new(std::fs::File::create(out.join("minutes.jsonl")).unwrap());
    let mut x = 1u64;
    let mut rnd = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x % 10_000) as f64
    };
    for m in 0..DAYS * 1440 {
        let minute = START_MS + m * 60_000;
        for t in 0..TRUCKS {
            let first = ((m as u32 + t as u32 * 7) * 3) % SEGMENTS;
            let segs: Vec<String> = (0..6)
                .map(|k| {
                    format!(
                        "[{},6,1,6,{:.3},{:.3},{:.1}]",
                        (first + k) % SEGMENTS,
                        200.0 + rnd() / 20.0,
                        50.0 + rnd() / 100.0,
                        if k == 0 { 230.0 } else { 0.0 }
                    )
                })
                .collect();
            writeln!(
                f,
                "{{\"truck\":\"HT{:03}\",\"minute\":\"-\",\"minute_ms\":{minute},\"samples\":60,\
                 \"min_kpa\":[-{:.1},-{:.1},-{:.1}],\"max_kpa\":[{:.1},{:.1},{:.1}],\"moving_empty\":0,\
                 \"moving_empty_mean_kpa\":null,\"moving_loaded\":55,\"moving_loaded_mean_kpa\":[12.5,-800.1,30.2],\
                 \"dfc_max\":1.745,\"loaded\":60,\"payload_t\":204.7,\"speed_kmh\":27.5,\"segments\":[{}]}}",
                101 + t,
                rnd(),
                rnd(),
                rnd(),
                rnd(),
                rnd(),
                rnd(),
                segs.join(",")
            )
            .unwrap();
        }
    }
    f.flush().unwrap();
    std::fs::metadata(out.join("minutes.jsonl")).unwrap().len()
}

fn get(addr: &str, path: &str) -> (u16, usize) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut body = Vec::new();
    s.read_to_end(&mut body).unwrap();
    let head = String::from_utf8_lossy(&body[..body.len().min(20)]).to_string();
    let status = head
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    (status, body.len())
}

fn timed(addr: &str, path: &str) -> (f64, f64, usize) {
    let mut ms: Vec<f64> = Vec::new();
    let mut bytes = 0;
    for _ in 0..21 {
        let t = Instant::now();
        let (status, n) = get(addr, path);
        ms.push(t.elapsed().as_secs_f64() * 1e3);
        assert_eq!(status, 200, "{path}");
        bytes = n;
    }
    ms.sort_by(f64::total_cmp);
    (ms[10], ms[20], bytes)
}

fn main() {
    let dir = tempfile::tempdir_in("target").unwrap();
    let out = dir.path();
    std::fs::write(out.join("segments.json"), "[]").unwrap();
    std::fs::write(
        out.join("segments.geojson"),
        r#"{"type":"FeatureCollection","features":[]}"#,
    )
    .unwrap();
    let t = Instant::now();
    let size = write_month(out);
    println!(
        "minutes.jsonl: {} lines, {:.0} MB (written in {:.1} s)",
        TRUCKS as i64 * DAYS * 1440,
        size as f64 / 1e6,
        t.elapsed().as_secs_f64()
    );
    let bin = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/release/haulmon");
    let started = Instant::now();
    let mut child = Command::new(&bin)
        .args(["serve", "--out"])
        .arg(out)
        .arg("--orders")
        .arg(out.join("orders.sqlite"))
        .args(["--bind", "127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("target/release/haulmon (cargo build --release first)");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .trim_start_matches("listening on http://")
        .trim_end_matches('/')
        .to_string();
    // The first answer waits for the first read of the whole file.
    let (status, _) = get(&addr, "/api/series/truck?truck=HT101&buckets=600");
    assert_eq!(status, 200);
    println!(
        "start to first answer (the whole file read): {:.2} s",
        started.elapsed().as_secs_f64()
    );
    for (what, path) in [
        (
            "truck, 600 buckets",
            "/api/series/truck?truck=HT108&buckets=600",
        ),
        (
            "truck, 5000 buckets",
            "/api/series/truck?truck=HT108&buckets=5000",
        ),
        (
            "segment, 600 buckets",
            "/api/series/segment?segment=42&buckets=600",
        ),
        (
            "segment, 5000 buckets",
            "/api/series/segment?segment=42&buckets=5000",
        ),
    ] {
        let (median, worst, bytes) = timed(&addr, path);
        println!(
            "{what}: a month, median {median:.1} ms, slowest {worst:.1} ms of 21 ({bytes} bytes)"
        );
    }
    let _ = child.kill();
    let _ = child.wait();
}
