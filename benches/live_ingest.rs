//! Live ingest: sustained samples/s from `haulmon publish` through the daemon's analysis, beside a replay
//! of the same logs in the same run (the baseline), and latency at 10,000 samples/s.
//!
//! Run: `cargo bench --bench live_ingest` (env `HAULMON_BENCH_LIVE_ROWS`, default 1,000,000; the latency
//! part sends `HAULMON_BENCH_LATENCY_ROWS`, default 150,000, at 10,000/s).
//! Both sides are the release binary as separate processes, over iceoryx2 shared memory, with the default
//! config (recording and segments on).

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use haulmon_core::config::Config;
use haulmon_synth::gen_log::{generate, GenSpec, Schedule};

const BIN: &str = env!("CARGO_BIN_EXE_haulmon");

fn make_logs(dir: &Path, rows_wanted: u64, trucks: usize) -> Vec<PathBuf> {
    let per_truck_day = 54_000.0;
    let hours = (24.0 * rows_wanted as f64 / (trucks as f64 * per_truck_day)).clamp(1.0, 24.0);
    let days = ((rows_wanted as f64 / (trucks as f64 * per_truck_day)).ceil() as u32).max(1);
    let config = Config::default();
    let ids: Vec<String> = config.fleet.keys().take(trucks).cloned().collect();
    let schedule = Schedule {
        start: (2019, 7, 1),
        days,
        hours_per_day: if days == 1 { hours } else { 24.0 },
    };
    let spec = GenSpec::for_fleet(&config, &ids, &[ids[1].clone()], schedule, 7, 0.0, false)
        .expect("spec");
    generate(&spec, dir).expect("generate").0
}

fn metrics(addr: &str) -> String {
    let mut s = std::net::TcpStream::connect(addr).expect("metrics");
    write!(s, "GET /metrics HTTP/1.0\r\nHost: x\r\n\r\n").unwrap();
    let mut t = String::new();
    s.read_to_string(&mut t).unwrap();
    t
}

fn counter(text: &str, name: &str) -> u64 {
    let key = format!("haulmon_{name}_total ");
    text.lines()
        .find_map(|l| l.strip_prefix(&key))
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(0)
}

/// p-quantile (upper bucket bound, s) of a histogram in Prometheus text.
fn quantile(text: &str, hist: &str, q: f64) -> Option<f64> {
    let prefix = format!("{hist}_bucket{{le=\"");
    let buckets: Vec<(f64, u64)> = text
        .lines()
        .filter_map(|l| l.strip_prefix(&prefix))
        .filter_map(|rest| {
            let (le, count) = rest.split_once("\"} ")?;
            Some((
                le.parse().unwrap_or(f64::INFINITY),
                count.trim().parse().ok()?,
            ))
        })
        .collect();
    let total = buckets.last()?.1;
    if total == 0 {
        return None;
    }
    let want = (q * total as f64).ceil() as u64;
    buckets.iter().find(|(_, c)| *c >= want).map(|(le, _)| *le)
}

struct Daemon {
    child: Child,
    addr: String,
}

fn start_daemon(config: &Path, out: &Path) -> Daemon {
    // Reaped by `stop` (SIGTERM, then wait), or below when it never comes up.
    #[allow(clippy::zombie_processes)]
    let mut child = Command::new(BIN)
        .args(["run", "--config"])
        .arg(config)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t = Instant::now();
    loop {
        if let Ok(a) = std::fs::read_to_string(out.join("metrics.addr")) {
            if a.ends_with('\n') {
                return Daemon {
                    child,
                    addr: a.trim().to_string(),
                };
            }
        }
        if t.elapsed() >= Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("daemon did not come up");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn peak_rss_mib(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches(" kB").trim().parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn stop(mut d: Daemon) {
    let _ = Command::new("kill")
        .args(["-TERM", &d.child.id().to_string()])
        .status();
    let _ = d.child.wait();
}

fn main() {
    let rows: u64 = std::env::var("HAULMON_BENCH_LIVE_ROWS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1_000_000);
    let latency_rows: u64 = std::env::var("HAULMON_BENCH_LATENCY_ROWS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(150_000);
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("live.toml");
    std::fs::write(
        &config,
        format!(
            "{}[live]\nservice_prefix = \"hmbench-{}\"\nmetrics_addr = \"127.0.0.1:0\"\n",
            std::env::var("HAULMON_BENCH_EXTRA_CONFIG").unwrap_or_default(),
            std::process::id()
        ),
    )
    .unwrap();
    let logs = make_logs(&dir.path().join("logs"), rows, 15);
    let n_rows: u64 = logs
        .iter()
        .map(|f| std::fs::read_to_string(f).unwrap().lines().count() as u64 - 1)
        .sum();
    println!("live ingest bench: {n_rows} rows in {} files", logs.len());

    // Baseline: replay of the same files, same binary, same config.
    let t = Instant::now();
    let st = Command::new(BIN)
        .arg("replay")
        .args(&logs)
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(dir.path().join("replay"))
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let replay_s = t.elapsed().as_secs_f64();
    println!(
        "  replay (baseline)          {:>10.0} samples/s  ({replay_s:.2} s)",
        n_rows as f64 / replay_s
    );

    // Sustained: publish at max rate, until the daemon has accepted every sample.
    let d = start_daemon(&config, &dir.path().join("live-max"));
    let t = Instant::now();
    let mut publisher = Command::new(BIN)
        .arg("publish")
        .args(&logs)
        .args(["--rate", "max", "--batch", "1024", "--config"])
        .arg(&config)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    while counter(&metrics(&d.addr), "accepted_samples") < n_rows {
        std::thread::sleep(Duration::from_millis(5));
    }
    let live_s = t.elapsed().as_secs_f64();
    publisher.wait().unwrap();
    let text = metrics(&d.addr);
    let rss = peak_rss_mib(d.child.id());
    stop(d);
    println!(
        "  publish -> run, max rate   {:>10.0} samples/s  ({live_s:.2} s), {:.2} x replay; daemon peak RSS {rss:.0} MiB",
        n_rows as f64 / live_s,
        replay_s / live_s
    );
    println!(
        "    per-batch processing p50 {:.3} ms, p99 {:.3} ms (1,024-sample batches)",
        quantile(&text, "haulmon_processing_latency_seconds", 0.5).unwrap_or(f64::NAN) * 1e3,
        quantile(&text, "haulmon_processing_latency_seconds", 0.99).unwrap_or(f64::NAN) * 1e3
    );

    // Latency at 10,000 samples/s.
    let llogs = make_logs(&dir.path().join("latency-logs"), latency_rows, 15);
    let d = start_daemon(&config, &dir.path().join("live-10k"));
    let out = Command::new(BIN)
        .arg("publish")
        .args(&llogs)
        .args(["--rate", "10000/s", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = metrics(&d.addr);
    stop(d);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ms = |h: &str, q: f64| quantile(&text, h, q).unwrap_or(f64::NAN) * 1e3;
    println!(
        "  at 10,000 samples/s: {} samples in {} batches, {:.1} s; {} alerts",
        report["samples_sent"],
        report["batches_sent"],
        report["elapsed_s"].as_f64().unwrap_or(0.0),
        counter(&text, "alerts")
    );
    for (name, h) in [
        (
            "publish -> alert published",
            "haulmon_publish_to_alert_latency_seconds",
        ),
        ("publish -> received", "haulmon_transport_latency_seconds"),
        ("received -> analysed", "haulmon_processing_latency_seconds"),
    ] {
        println!(
            "    {name:<28} p50 {:>8.3} ms  p99 {:>8.3} ms",
            ms(h, 0.5),
            ms(h, 0.99)
        );
    }
    println!("  (latency quantiles are histogram bucket bounds, resolution 25 %)");
}
