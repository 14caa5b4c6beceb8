//! End-to-end tests of live ingest: `haulmon publish` (and a Python publisher) into `haulmon run` over
//! iceoryx2 shared memory, with publishers and the daemon killed along the way.
//!
//! The oracle is `haulmon replay` of the same logs: the daemon must end with exactly its alerts (as a set:
//! batches arrive in another grouping, so lines within a batch may come in another order), none twice.

use std::collections::BTreeSet;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use crate::common::{ok, replay, replay_to, sample_logs};

const SAMPLE_ROWS: u64 = 32_270;

/// A config with its own service names, free metrics and feed ports and short timeouts, so tests run side
/// by side.
/// `extra` is TOML appended after the `[live]` keys (more `[live]` keys, or other tables).
pub(crate) fn live_config(dir: &Path, name: &str, extra: &str) -> PathBuf {
    let path = dir.join("live.toml");
    std::fs::write(
        &path,
        format!(
            "[live]\nservice_prefix = \"hmtest-{name}-{}\"\nmetrics_addr = \"127.0.0.1:0\"\n\
             housekeeping_interval_ms = 100\n{extra}\n[feed]\nbind = \"127.0.0.1:0\"\n",
            std::process::id()
        ),
    )
    .unwrap();
    path
}

pub(crate) struct Daemon {
    child: Child,
    out: PathBuf,
    addr: String,
    stderr: PathBuf,
}

/// A test that fails must not leave a daemon behind.
impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Daemon {
    pub(crate) fn start(config: &Path, out: &Path, env: &[(&str, &str)]) -> Daemon {
        Daemon::start_with(config, out, env, &[])
    }

    fn start_with(config: &Path, out: &Path, env: &[(&str, &str)], args: &[&str]) -> Daemon {
        let _ = std::fs::remove_file(out.join("metrics.addr"));
        let stderr = out.with_file_name(format!(
            "daemon-{}.err",
            std::fs::read_dir(out.parent().unwrap()).unwrap().count()
        ));
        let mut cmd = crate::common::command();
        cmd.args(["run", "--config"])
            .arg(config)
            .arg("--out")
            .arg(out)
            .args(args)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&stderr).unwrap());
        for (k, v) in env {
            cmd.env(k, v);
        }
        // Reaped by `Daemon`'s Drop, or below when it never comes up.
        #[allow(clippy::zombie_processes)]
        let mut child = cmd.spawn().expect("start haulmon run");
        let start = Instant::now();
        loop {
            if let Ok(a) = std::fs::read_to_string(out.join("metrics.addr")) {
                if a.ends_with('\n') {
                    return Daemon {
                        child,
                        out: out.to_path_buf(),
                        addr: a.trim().to_string(),
                        stderr,
                    };
                }
            }
            if start.elapsed() >= Duration::from_secs(60) {
                // Not left running behind a failed test.
                let _ = child.kill();
                let _ = child.wait();
                panic!("daemon did not come up");
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// A counter from /metrics (`haulmon_{name}_total`).
    pub(crate) fn counter(&self, name: &str) -> u64 {
        let mut s = std::net::TcpStream::connect(&self.addr).expect("metrics port");
        write!(s, "GET /metrics HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n").unwrap();
        let mut text = String::new();
        s.read_to_string(&mut text).unwrap();
        let key = format!("haulmon_{name}_total ");
        text.lines()
            .find_map(|l| l.strip_prefix(&key))
            .unwrap_or_else(|| panic!("no {key} in metrics"))
            .trim()
            .parse()
            .unwrap()
    }

    pub(crate) fn wait_for(&self, name: &str, at_least: u64) {
        let start = Instant::now();
        while self.counter(name) < at_least {
            assert!(
                start.elapsed() < Duration::from_secs(120),
                "{name} stayed at {} < {at_least}",
                self.counter(name)
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Send the daemon signal `name` (as `kill -s NAME`).
    fn signal(&self, name: &str) {
        let pid = self.child.id().to_string();
        assert!(Command::new("kill")
            .args(["-s", name, &pid])
            .status()
            .unwrap()
            .success());
    }

    /// SIGTERM, and a clean exit.
    fn terminate(&mut self) {
        self.signal("TERM");
        let status = self.child.wait().unwrap();
        assert!(
            status.success(),
            "daemon failed ({status}): {}",
            std::fs::read_to_string(&self.stderr).unwrap_or_default()
        );
    }

    /// SIGTERM, and the run's report (run.json), after a clean exit.
    pub(crate) fn stop(mut self) -> serde_json::Value {
        self.terminate();
        serde_json::from_str(&std::fs::read_to_string(self.out.join("run.json")).unwrap()).unwrap()
    }

    /// kill -9 (done by Drop).
    pub(crate) fn kill(self) {}
}

fn publish(config: &Path, rate: &str) -> Command {
    let mut cmd = crate::common::command();
    cmd.arg("publish")
        .args(sample_logs(".csv"))
        .args(["--rate", rate, "--wait-s", "30", "--config"])
        .arg(config);
    cmd
}

/// `haulmon publish` of the sample logs under a stable publisher id, running: its JSON report comes on
/// stdout at the end (`ok(&child.wait_with_output().unwrap())`).
fn spawn_publisher(config: &Path, rate: &str, id: &str) -> Child {
    publish(config, rate)
        .args(["--publisher-id", id])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect()
}

/// Alerts of a replay of the sample, the oracle.
fn replay_alerts(dir: &Path) -> Vec<String> {
    let out = dir.join("replay");
    replay(&sample_logs(".csv"), &["--out", out.to_str().unwrap()]);
    lines(&out.join("alerts.jsonl"))
}

/// The lines of a log the daemon rotates (`alerts.jsonl` and its parts `alerts.NNNNNNNN.jsonl`), in
/// order: the numbered parts, then the active file.
fn log_lines(out: &Path, stem: &str, ext: &str) -> Vec<String> {
    let mut parts = log_parts(out, stem, ext);
    parts.push(out.join(format!("{stem}.{ext}")));
    parts
        .iter()
        .filter(|p| p.exists())
        .flat_map(|p| lines(p))
        .collect()
}

/// The rotated parts of a log, in order.
fn log_parts(out: &Path, stem: &str, ext: &str) -> Vec<PathBuf> {
    let mut parts: Vec<PathBuf> = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let name = p.file_name().unwrap().to_str().unwrap();
            name.strip_prefix(&format!("{stem}."))
                .and_then(|r| r.strip_suffix(&format!(".{ext}")))
                .is_some_and(|n| n.len() == 8 && n.bytes().all(|b| b.is_ascii_digit()))
        })
        .collect();
    parts.sort();
    parts
}

/// The daemon's alerts (across the rotated parts) equal the replay's as a set, and no alert id appears
/// twice.
fn assert_same_alerts(daemon_out: &Path, expected: &[String]) {
    let got = log_lines(daemon_out, "alerts", "jsonl");
    let ids: Vec<String> = got
        .iter()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["id"].as_str().unwrap().to_string()
        })
        .collect();
    let unique: BTreeSet<&String> = ids.iter().collect();
    assert_eq!(unique.len(), ids.len(), "an alert id was written twice");
    assert_same_lines(got.iter(), expected.iter());
}

/// The daemon's lines `got` are the replay's `want` as sets; else the first few of each side's own.
fn assert_same_lines<'a>(
    got: impl Iterator<Item = &'a String>,
    want: impl Iterator<Item = &'a String>,
) {
    let got: BTreeSet<&String> = got.collect();
    let want: BTreeSet<&String> = want.collect();
    let missing: Vec<_> = want.difference(&got).take(3).collect();
    let extra: Vec<_> = got.difference(&want).take(3).collect();
    assert!(
        missing.is_empty() && extra.is_empty(),
        "missing {missing:?}\nextra {extra:?}"
    );
}

/// The daemon's incident records (across incidents.jsonl's rotated parts) are the replay's in
/// `replay_out`, and no record (`id`, `seq`) was written twice: a restart resumes the incidents it had,
/// with the same ids.
fn assert_same_incidents(daemon_out: &Path, replay_out: &Path) {
    let got = log_lines(daemon_out, "incidents", "jsonl");
    let keys: Vec<String> = got
        .iter()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            format!("{}#{}", v["id"].as_str().unwrap(), v["seq"])
        })
        .collect();
    let unique: BTreeSet<&String> = keys.iter().collect();
    assert_eq!(
        unique.len(),
        keys.len(),
        "an incident record was written twice"
    );
    let want = lines(&replay_out.join("incidents.jsonl"));
    assert!(!want.is_empty(), "the sample has incidents to compare");
    assert_same_lines(got.iter(), want.iter());
}

#[test]
fn live_stream_gives_the_replay_alerts_summary_segments_and_work_orders() {
    let dir = tempfile::tempdir().unwrap();
    // A grading threshold low enough that the sample opens work orders, for both sides; a surrogate
    // load grid other than the built-in one, whose tables ship with haulmon and are never cached, so
    // that the daemon's cache holds a surrogate entry to check.
    let config = live_config(
        dir.path(),
        "equal",
        "[segments]\nwork_order_priority = 0.2\nfe_surrogate_loads_kn = [500.0]\n",
    );
    let out = dir.path().join("live");
    let live_db = dir.path().join("live-orders.db");
    let daemon = Daemon::start_with(&config, &out, &[], &["--orders", live_db.to_str().unwrap()]);
    // One daemon per folder.
    let second = crate::common::haulmon(&[
        "run",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!second.status.success());
    assert!(
        String::from_utf8_lossy(&second.stderr).contains("another `haulmon run` is using"),
        "{}",
        String::from_utf8_lossy(&second.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&ok(&publish(&config, "max").output().unwrap())).unwrap();
    assert_eq!(report["samples_sent"], SAMPLE_ROWS);
    assert_eq!(report["samples_confirmed"], SAMPLE_ROWS);
    daemon.wait_for("accepted_samples", SAMPLE_ROWS);
    let run = daemon.stop();
    assert_eq!(run["accepted_samples"], SAMPLE_ROWS);
    assert_eq!(run["dropped_samples"], 0);
    // The daemon keeps its calibrations under its own folder (`calibration_cache.dir` = "").
    let cached: Vec<String> = std::fs::read_dir(out.join("calibrations"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    for kind in ["roughness-", "unit-strains-", "fe-surrogate-"] {
        assert!(cached.iter().any(|k| k.starts_with(kind)), "{cached:?}");
    }

    let replay_out = dir.path().join("replay");
    let replay_db = dir.path().join("replay-orders.db");
    replay_to(&sample_logs(".csv"), &config, &replay_out, Some(&replay_db));
    let expected = lines(&replay_out.join("alerts.jsonl"));
    assert!(expected.len() > 100, "the sample has alerts to compare");
    assert_same_alerts(&out, &expected);
    assert_same_incidents(&out, &replay_out);
    // The summary and the segment report are the replay's, but for the input names.
    let read = |p: PathBuf| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    let mut live = read(out.join("summary.json"));
    let mut rep = read(replay_out.join("summary.json"));
    live["inputs"] = serde_json::Value::Null;
    rep["inputs"] = serde_json::Value::Null;
    assert_eq!(live, rep);
    assert_eq!(
        read(out.join("segments.json")),
        read(replay_out.join("segments.json"))
    );
    // The same work orders, opened at the same sample times.
    let orders = |db: &Path| -> serde_json::Value {
        serde_json::from_str(&ok(&crate::common::haulmon(&[
            "orders",
            "--db",
            db.to_str().unwrap(),
            "list",
            "--json",
        ])))
        .unwrap()
    };
    let (lo, ro) = (orders(&live_db), orders(&replay_db));
    assert!(ro.as_array().unwrap().len() >= 3, "{ro}");
    assert_eq!(lo, ro);
}

#[test]
fn a_killed_publisher_is_cleaned_up_and_a_new_one_carries_on() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(dir.path(), "pubkill", "");
    let out = dir.path().join("live");
    let daemon = Daemon::start(&config, &out, &[]);
    let mut first = publish(&config, "20000/s")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    daemon.wait_for("accepted_samples", 4_000);
    first.kill().unwrap(); // kill -9, mid-stream
    first.wait().unwrap();
    let accepted_before = daemon.counter("accepted_samples");
    assert!(accepted_before < SAMPLE_ROWS, "the kill came mid-stream");
    daemon.wait_for("dead_nodes_cleaned", 1);

    // The new publisher resends the whole log: what was accepted already is rejected as a repeat (time
    // order per truck), the rest is accepted, so every sample is taken exactly once.
    let report: serde_json::Value =
        serde_json::from_str(&ok(&publish(&config, "max").output().unwrap())).unwrap();
    assert_eq!(report["samples_confirmed"], SAMPLE_ROWS);
    let run = daemon.stop();
    assert_eq!(run["accepted_samples"], SAMPLE_ROWS);
    let rejected = run["rejected_samples"].as_u64().unwrap();
    assert!(
        rejected >= accepted_before,
        "{rejected} < {accepted_before}"
    );
    for row in lines(&out.join("rejected.csv")).iter().skip(1) {
        assert!(
            row.contains(",time_backwards,") || row.contains(",duplicate_row,"),
            "{row}"
        );
    }
    assert_same_alerts(&out, &replay_alerts(dir.path()));
    // The resent samples are no clock jump: the incidents are the replay's.
    assert_same_incidents(&out, &dir.path().join("replay"));
    assert_same_minutes(&out, &dir.path().join("replay"));
}

/// The daemon's per-minute aggregates (minutes.jsonl across its rotated parts) are the replay's in
/// `replay_out`, and no line was written twice: a restart skips the minutes it wrote before its kill
/// and writes the ones it had open again, the same (#36). A truck's minute written again (its stream
/// ended within it and went on) supersedes the earlier line, as docs/OUTPUTS.md says: the last line
/// of each truck and minute is compared.
fn assert_same_minutes(daemon_out: &Path, replay_out: &Path) {
    let got = log_lines(daemon_out, "minutes", "jsonl");
    let unique: BTreeSet<&String> = got.iter().collect();
    assert_eq!(unique.len(), got.len(), "a minute's line was written twice");
    let mut last: std::collections::BTreeMap<String, &String> = Default::default();
    for l in &got {
        let v: serde_json::Value = serde_json::from_str(l).unwrap();
        last.insert(
            format!("{}@{}", v["truck"].as_str().unwrap(), v["minute_ms"]),
            l,
        );
    }
    let want = lines(&replay_out.join("minutes.jsonl"));
    assert!(want.len() > 100, "the sample has minutes to compare");
    assert_same_lines(last.values().copied(), want.iter());
}

#[test]
fn daemon_crashes_lose_and_duplicate_no_alert() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(dir.path(), "crash", "");
    let out = dir.path().join("live");

    // 1. The daemon aborts right after journaling a batch, before analysing it, mid-stream.
    let mut crashing = Daemon::start(
        &config,
        &out,
        &[("HAULMON_FAILPOINT", "abort-after-journal:15000")],
    );
    let mut first = publish(&config, "max")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let status = crashing.child.wait().unwrap();
    assert!(!status.success(), "the failpoint aborts the daemon");
    let written_before = lines(&out.join("alerts.jsonl")).len();
    let _ = first.kill();
    let _ = first.wait();

    // 2. Restart: the journal is replayed; the whole log is sent again and only the rest is taken.
    let second = Daemon::start(&config, &out, &[]);
    assert!(second.counter("journal_replayed_samples") >= 15_000);
    // Every alert written before the crash is derived again from the journal and recognised by its id.
    assert_eq!(
        second.counter("alerts_deduplicated") as usize,
        written_before
    );
    let report: serde_json::Value =
        serde_json::from_str(&ok(&publish(&config, "max").output().unwrap())).unwrap();
    assert_eq!(report["samples_confirmed"], SAMPLE_ROWS);
    second.wait_for("journal_samples", SAMPLE_ROWS);
    // 3. kill -9 with every sample journaled and events still open.
    second.kill();

    // The killed run's recording has no index, but its complete chunks read as a stream.
    let recordings = recordings_in_order(&out);
    if let Some(n) = streamed_messages(recordings.last().unwrap()) {
        assert!(n > 10_000, "only {n} messages survived the kill");
    }

    // 4. A third start rebuilds everything from the journal; a clean stop closes the open events.
    let third = Daemon::start(&config, &out, &[]);
    assert_eq!(third.counter("journal_replayed_samples"), SAMPLE_ROWS);
    third.stop();
    assert_same_alerts(&out, &replay_alerts(dir.path()));
    assert_same_incidents(&out, &dir.path().join("replay"));
    assert_same_minutes(&out, &dir.path().join("replay"));
}

/// The daemon's recordings (`recording-*.mcap`) in `out`, in the order it wrote them.
fn recordings_in_order(out: &Path) -> Vec<PathBuf> {
    let mut recordings: Vec<PathBuf> = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    // In the daemon's order: a second file started within the same second is `recording-{T}-2.mcap`,
    // which sorts before `recording-{T}.mcap` by name (a warm start is that quick).
    recordings.sort_by_key(|p| {
        let stem = p.file_stem().unwrap().to_string_lossy().into_owned();
        match stem.rsplit_once('-') {
            Some((t, n)) if n.bytes().all(|b| b.is_ascii_digit()) && t.contains('T') => {
                (t.to_string(), n.parse::<u32>().unwrap())
            }
            _ => (stem, 1),
        }
    });
    recordings
}

/// Issue #35 in the daemon: its recordings hold its incident records, each at most once, in the order
/// of incidents.jsonl, every field the same, across a kill -9 and a SIGTERM restart under a running
/// publisher (a restart skips the records already written, in the file and in the recording alike). As
/// for the samples and alerts, the killed daemon's unfinished last chunk is lost, and what a restart
/// writes while it rebuilds from the journal (before its recording starts) is in incidents.jsonl only:
/// every record written after the second start, over the SIGTERM restart, is recorded.
#[test]
fn daemon_recordings_hold_each_incident_record_once_across_restarts() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(dir.path(), "rec-incidents", "");
    let out = dir.path().join("live");
    let first = Daemon::start(&config, &out, &[]);
    let publisher = spawn_publisher(&config, "4000/s", "gw-rec-incidents");
    first.wait_for("journal_samples", SAMPLE_ROWS / 4);
    first.kill();
    let second = Daemon::start(&config, &out, &[]);
    // Records up to here may be missing from the recordings; none after.
    let rebuilt = log_lines(&out, "incidents", "jsonl").len();
    second.wait_for("journal_samples", SAMPLE_ROWS / 2);
    second.stop();
    let third = Daemon::start(&config, &out, &[]);
    let report: serde_json::Value =
        serde_json::from_str(&ok(&publisher.wait_with_output().unwrap())).unwrap();
    assert_eq!(report["samples_confirmed"], SAMPLE_ROWS, "{report}");
    let run = third.stop();
    assert_each_sample_once(&run, dir.path(), &out);
    if !crate::common::python_module(
        "mcap_protobuf.decoder",
        "HAULMON_REQUIRE_PY_MCAP",
        "pip install mcap mcap-protobuf-support",
    ) {
        return;
    }
    let all = dir.path().join("incidents-all.jsonl");
    let lines = log_lines(&out, "incidents", "jsonl");
    std::fs::write(&all, lines.join("\n") + "\n").unwrap();
    // The second's and the third's (the first's, killed before its first chunk was full, has no
    // message and is deleted at the next start).
    let recordings = recordings_in_order(&out);
    assert!(recordings.len() >= 2, "{recordings:?}");
    let check = Command::new("python3")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/check_mcap.py"))
        .arg("--incidents-across")
        .arg(&all)
        .args(&recordings)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&check.stdout);
    assert!(
        check.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&check.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(said.trim()).unwrap();
    assert_eq!(v["lines"], lines.len(), "{said}");
    let missing: Vec<u64> = serde_json::from_value(v["missing"].clone()).unwrap();
    assert_eq!(
        v["recorded"].as_u64().unwrap() as usize + missing.len(),
        lines.len()
    );
    assert!(
        missing.iter().all(|&i| (i as usize) < rebuilt),
        "records written after the second start are missing: {missing:?} (rebuilt {rebuilt}) {said}"
    );
    assert!(
        v["recorded"].as_u64().unwrap() as usize >= lines.len() - rebuilt,
        "{said}"
    );
}

/// The summary without its input names, which differ between a replay and a live stream.
fn summary_of(out: &Path) -> serde_json::Value {
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    v["inputs"] = serde_json::Value::Null;
    v
}

/// Every sample of the sample logs taken exactly once, counting those the last start restored from a
/// snapshot or rebuilt from the journal: none rejected as a repeat, none counted lost, and the alerts
/// are a replay's.
fn assert_each_sample_once(run: &serde_json::Value, dir: &Path, out: &Path) {
    let taken = run["snapshot_restored_samples"].as_u64().unwrap()
        + run["journal_replayed_samples"].as_u64().unwrap()
        + run["accepted_samples"].as_u64().unwrap();
    assert_eq!(taken, SAMPLE_ROWS, "{run}");
    assert_eq!(run["rejected_samples"], 0, "{run}");
    assert_eq!(run["dropped_samples"], 0, "{run}");
    assert_same_alerts(out, &replay_alerts(dir));
    assert_same_incidents(out, &dir.join("replay"));
    assert_same_minutes(out, &dir.join("replay"));
}

/// Acknowledged delivery (docs/LIVE.md, "Delivery"): the daemon is killed with -9 and later stopped with
/// SIGTERM while one publisher keeps sending, and restarted each time; the publisher resends what the
/// daemon had not confirmed, and the daemon skips what its journal holds. Nothing is republished by
/// hand, and the end is the replay's. At 8111aae each restart lost one subscriber buffer of samples
/// (558 at 2,000 samples/s) and 26 of 520 alerts, while the publisher counted them confirmed.
#[test]
fn daemon_restarts_under_a_running_publisher_lose_and_duplicate_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(dir.path(), "restarts", "");
    let out = dir.path().join("live");
    let first = Daemon::start(&config, &out, &[]);
    let publisher = spawn_publisher(&config, "4000/s", "gw-restarts");
    first.wait_for("journal_samples", SAMPLE_ROWS / 4);
    first.kill();
    let second = Daemon::start(&config, &out, &[]);
    let replayed = second.counter("journal_replayed_samples");
    assert!(
        replayed < SAMPLE_ROWS / 2,
        "the kill came early: {replayed}"
    );
    second.wait_for("journal_samples", SAMPLE_ROWS / 2);
    let graceful = second.stop();
    assert_eq!(graceful["rejected_samples"], 0, "{graceful}");
    let third = Daemon::start(&config, &out, &[]);
    assert!(
        third.counter("journal_replayed_samples") < SAMPLE_ROWS,
        "the stop came mid-stream"
    );
    let report: serde_json::Value =
        serde_json::from_str(&ok(&publisher.wait_with_output().unwrap())).unwrap();
    assert_eq!(report["samples_sent"], SAMPLE_ROWS, "{report}");
    assert_eq!(report["samples_confirmed"], SAMPLE_ROWS, "{report}");
    assert!(report["resends"].as_u64().unwrap() >= 1, "{report}");
    let run = third.stop();
    assert_each_sample_once(&run, dir.path(), &out);
    assert!(std::fs::read_to_string(out.join("ingest_gaps.jsonl"))
        .unwrap_or_default()
        .is_empty());
    assert_eq!(summary_of(&out), summary_of(&dir.path().join("replay")));
}

/// A full disk under the journal (simulated by the test hook `journal-full-while`, as the real one is
/// needed by everything else): the daemon takes no batch and sends no receipt while its journal refuses
/// writes, keeps running, and takes everything once space returns, from the publisher's spool. At 8111aae
/// a failed append stopped the daemon, and the batches in its buffer were lost.
#[test]
fn a_full_journal_takes_nothing_until_space_returns_and_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(dir.path(), "diskfull", "");
    let out = dir.path().join("live");
    let full = dir.path().join("disk-is-full");
    let hook = format!("journal-full-while:{}", full.display());
    let daemon = Daemon::start(&config, &out, &[("HAULMON_FAILPOINT", &hook)]);
    let mut publisher = spawn_publisher(&config, "4000/s", "gw-diskfull");
    daemon.wait_for("accepted_samples", SAMPLE_ROWS / 4);
    std::fs::write(&full, b"").unwrap();
    daemon.wait_for("journal_write_errors", 1);
    let held = daemon.counter("accepted_samples");
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(daemon.counter("accepted_samples"), held, "taken while full");
    assert!(daemon.counter("journal_write_errors") >= 2, "asked again");
    assert!(
        publisher.try_wait().unwrap().is_none(),
        "the publisher waits"
    );
    std::fs::remove_file(&full).unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&ok(&publisher.wait_with_output().unwrap())).unwrap();
    assert_eq!(report["samples_confirmed"], SAMPLE_ROWS, "{report}");
    assert_each_sample_once(&daemon.stop(), dir.path(), &out);
}

/// Honest receipts when an outage outlasts the publisher's spool (#34): the journal refuses writes for
/// 8 s while a publisher with a 5,000-sample spool and a 2 s block timeout streams at 4,000 samples/s, so
/// it forgets its oldest batches. The daemon loses exactly those: it asks for the batches the publisher
/// kept after them instead of writing them off with the gap, the publisher's `spool_dropped_samples` is
/// the daemon's `dropped_samples`, and its `samples_confirmed` is what the journal holds. At 0bddbb9 the
/// batch after the forgotten ones was taken with the whole gap written off, the kept batches in it
/// included (772 samples forgotten, 5,516 counted lost), and `samples_confirmed` said 32,270.
#[test]
fn a_spool_that_overflows_loses_exactly_what_it_forgot_and_both_sides_agree() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(
        dir.path(),
        "spooloverflow",
        "publisher_spool_samples = 5000\npublish_block_timeout_s = 2\n",
    );
    let out = dir.path().join("live");
    let full = dir.path().join("disk-is-full");
    let hook = format!("journal-full-while:{}", full.display());
    let daemon = Daemon::start(&config, &out, &[("HAULMON_FAILPOINT", &hook)]);
    let publisher = spawn_publisher(&config, "4000/s", "gw-overflow");
    daemon.wait_for("accepted_samples", SAMPLE_ROWS / 4);
    std::fs::write(&full, b"").unwrap();
    std::thread::sleep(Duration::from_secs(8));
    std::fs::remove_file(&full).unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&ok(&publisher.wait_with_output().unwrap())).unwrap();
    let run = daemon.stop();
    let forgot = report["spool_dropped_samples"].as_u64().unwrap();
    assert!(forgot > 0, "the spool never overflowed: {report}");
    assert_eq!(run["dropped_samples"], forgot, "{run}\n{report}");
    let journaled = run["snapshot_restored_samples"].as_u64().unwrap()
        + run["journal_replayed_samples"].as_u64().unwrap()
        + run["accepted_samples"].as_u64().unwrap()
        + run["rejected_samples"].as_u64().unwrap();
    assert_eq!(report["samples_confirmed"], journaled, "{run}\n{report}");
    assert_eq!(journaled + forgot, SAMPLE_ROWS, "{run}\n{report}");
}

/// A small tmpfs the test mounts (as root; unmounted when dropped), for a disk that really fills.
struct Tmpfs(PathBuf);

impl Tmpfs {
    /// None where mounting is not allowed (not root, or no CAP_SYS_ADMIN): the full-disk test skips
    /// then, unless `HAULMON_REQUIRE_TMPFS` is set (as .ci/run does), which makes it fail instead.
    fn mount(path: &Path, mib: u32) -> Option<Tmpfs> {
        std::fs::create_dir_all(path).unwrap();
        let mounted = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={mib}m"), "tmpfs"])
            .arg(path)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if !mounted {
            assert!(
                std::env::var_os("HAULMON_REQUIRE_TMPFS").is_none(),
                "HAULMON_REQUIRE_TMPFS is set and a tmpfs cannot be mounted at {}",
                path.display()
            );
            eprintln!("skipped: cannot mount a tmpfs (not root?)");
            return None;
        }
        Some(Tmpfs(path.to_path_buf()))
    }

    /// Fill it with one file until `leave` bytes are free (0: to the last byte); the file is returned
    /// for the test to delete ("space returns").
    fn fill(&self, leave: u64) -> PathBuf {
        let n = std::fs::read_dir(&self.0).unwrap().count();
        let path = self.0.join(format!("filler-{n}"));
        let mut f = std::fs::File::create(&path).unwrap();
        let df = Command::new("df")
            .args(["-B1", "--output=avail"])
            .arg(&self.0)
            .output()
            .unwrap();
        let avail: u64 = String::from_utf8_lossy(&df.stdout)
            .lines()
            .nth(1)
            .and_then(|l| l.trim().parse().ok())
            .expect("df gives the free bytes");
        let mut left = avail.saturating_sub(leave);
        let chunk = vec![0u8; 1 << 20];
        while left > 0 {
            let n = left.min(chunk.len() as u64) as usize;
            if f.write_all(&chunk[..n]).is_err() {
                break;
            }
            left -= n as u64;
        }
        if leave == 0 {
            for size in [4096, 1] {
                while f.write_all(&chunk[..size]).is_ok() {}
            }
        }
        path
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// The series of a labelled counter (`haulmon_{name}_total{...}`): labels and count.
fn labelled_counter(daemon: &Daemon, name: &str) -> BTreeSet<(String, u64)> {
    let mut s = std::net::TcpStream::connect(&daemon.addr).expect("metrics port");
    write!(s, "GET /metrics HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let key = format!("haulmon_{name}_total{{");
    text.lines()
        .filter_map(|l| l.strip_prefix(&key))
        .filter_map(|l| {
            let (labels, n) = l.split_once("} ")?;
            Some((labels.to_string(), n.trim().parse().ok()?))
        })
        .collect()
}

/// Whether the daemon counted a failed write of `file` (`haulmon_write_errors_total{file}` above 0).
fn write_errors_counted(daemon: &Daemon, file: &str) -> bool {
    labelled_counter(daemon, "write_errors")
        .iter()
        .any(|(labels, n)| *n > 0 && labels == &format!("file=\"{file}\""))
}

/// A real full disk (#34 item 2): the daemon's folder is a 64 MiB tmpfs, filled while a publisher
/// streams, first to 256 KiB (the recording's 1 MiB writes fail while the journal's still pass), then to
/// the last byte, for some seconds, then emptied; later filled again and the daemon stopped with SIGTERM.
/// At 0bddbb9 the recording's first failed write ended the daemon with exit 1 ("cannot write
/// …/recording-*.mcap"), and with the recording off the next report did ("cannot write segments.json"),
/// as did a SIGTERM while full. Now every writer waits or retries: the daemon stays up, counts the
/// failures per file, pauses the recording and resumes it in a new file that notes the gap, stops with
/// exit 0 on the full disk, and after space returns its alerts and summary are a replay's, every sample
/// taken once.
#[test]
fn a_full_disk_stops_nothing_and_loses_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("live");
    let Some(disk) = Tmpfs::mount(&out, 64) else {
        return;
    };
    let config = live_config(
        dir.path(),
        "fulldisk",
        // A big recording in small chunks: it meets the full disk before the journal does.
        "report_interval_minutes = 0.005\nsnapshot_interval_minutes = 0.02\nrecording_chunk_kib = 64\n\
         [recording]\nencoding = \"json\"\nzstd_level = -50\n",
    );
    let mut daemon = Daemon::start(&config, &out, &[]);
    let publisher = spawn_publisher(&config, "4000/s", "gw-fulldisk");
    daemon.wait_for("accepted_samples", SAMPLE_ROWS / 5);
    // Full to the last byte but for ballast files of 32 KiB, given back one at a time: each lets the
    // journal take a batch or two, never enough for a 64 KiB chunk of the recording, whose next write
    // then fails.
    let ballast: Vec<PathBuf> = (0..64)
        .map(|i| {
            let p = disk.0.join(format!("ballast-{i}"));
            std::fs::write(&p, vec![0u8; 32 << 10]).unwrap();
            p
        })
        .collect();
    let filler = disk.fill(0);
    let mut given_back = ballast.iter();
    while !write_errors_counted(&daemon, "recording") {
        let Some(b) = given_back.next() else {
            panic!(
                "the recording never met the full disk: {}",
                std::fs::read_to_string(&daemon.stderr).unwrap_or_default()
            );
        };
        std::fs::remove_file(b).unwrap();
        std::thread::sleep(Duration::from_millis(150));
    }
    // And full for a while: the journal refuses, the reports fail.
    disk.fill(0);
    std::thread::sleep(Duration::from_secs(2));
    assert!(
        daemon.child.try_wait().unwrap().is_none(),
        "the full disk stopped the daemon: {}",
        std::fs::read_to_string(&daemon.stderr).unwrap_or_default()
    );
    let series = labelled_counter(&daemon, "write_errors");
    // Every file's series is there from the start, at 0.
    assert!(series.len() >= 8, "{series:?}");
    let failing: BTreeSet<String> = series
        .into_iter()
        .filter(|&(_, n)| n > 0)
        .map(|(labels, _)| labels)
        .collect();
    for file in ["journal", "recording", "reports"] {
        assert!(
            failing.contains(&format!("file=\"{file}\"")),
            "no write error counted for {file}: {failing:?}\n{}",
            std::fs::read_to_string(&daemon.stderr).unwrap_or_default()
        );
    }
    for f in std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().path()) {
        let name = f.file_name().unwrap().to_str().unwrap();
        if name.starts_with("ballast-") || name.starts_with("filler-") {
            std::fs::remove_file(&f).unwrap();
        }
    }
    let _ = filler;
    let report: serde_json::Value =
        serde_json::from_str(&ok(&publisher.wait_with_output().unwrap())).unwrap();
    assert_eq!(report["samples_confirmed"], SAMPLE_ROWS, "{report}");
    let stderr = daemon.stderr.clone();
    assert_each_sample_once(&daemon.stop(), dir.path(), &out);
    // The recording resumed in a new file whose metadata says what the paused one lacks.
    let noted = std::fs::read_dir(&out).unwrap().any(|e| {
        let p = e.unwrap().path();
        p.extension().is_some_and(|x| x == "mcap")
            && std::fs::read(&p)
                .unwrap()
                .windows(21)
                .any(|w| w == b"haulmon.recording_gap")
    });
    assert!(
        noted,
        "no recording notes the gap: {}",
        std::fs::read_to_string(&stderr).unwrap_or_default()
    );

    // A stop on a full disk is a clean stop, and the next start, with space, has everything.
    let mut daemon = Daemon::start(&config, &out, &[]);
    let filler = disk.fill(0);
    std::thread::sleep(Duration::from_millis(500));
    daemon.terminate();
    std::fs::remove_file(&filler).unwrap();
    let run = Daemon::start(&config, &out, &[]).stop();
    assert_eq!(
        run["snapshot_restored_samples"].as_u64().unwrap()
            + run["journal_replayed_samples"].as_u64().unwrap(),
        SAMPLE_ROWS,
        "{run}"
    );
    assert_same_alerts(&out, &replay_alerts(dir.path()));
    assert_same_incidents(&out, &dir.path().join("replay"));
    assert_same_minutes(&out, &dir.path().join("replay"));
}

/// An alert is published (the feed's event stream, `haulmon_alerts_total`) only once alerts.jsonl holds
/// it. Found from outside: with alerts.jsonl on a full disk (a symlink onto a full tmpfs, while the
/// journal's disk has room) the alert went out on the event stream while it was only in memory. Here
/// nothing is published while the file refuses, intake waits, and once space returns the alerts reach
/// the file and the stream, the file ending as a replay's.
#[test]
fn an_alert_is_published_only_once_alerts_jsonl_holds_it() {
    let dir = tempfile::tempdir().unwrap();
    let Some(disk) = Tmpfs::mount(&dir.path().join("alerts-disk"), 1) else {
        return;
    };
    let config = live_config(dir.path(), "alerts-order", "");
    let out = dir.path().join("live");
    std::fs::create_dir_all(&out).unwrap();
    std::os::unix::fs::symlink(disk.0.join("alerts.jsonl"), out.join("alerts.jsonl")).unwrap();
    let filler = disk.fill(0);
    let daemon = Daemon::start(&config, &out, &[]);
    let addr = feed_addr(&out);
    let mut sse = std::net::TcpStream::connect(&addr).unwrap();
    write!(sse, "GET /api/events HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
    sse.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let alerts_seen = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let seen = alerts_seen.clone();
    std::thread::spawn(move || {
        let mut r = std::io::BufReader::new(sse);
        let mut line = String::new();
        let until = Instant::now() + Duration::from_secs(120);
        while Instant::now() < until {
            line.clear();
            match std::io::BufRead::read_line(&mut r, &mut line) {
                Ok(0) => return,
                Ok(_) if line.trim_end() == "event: alert" => {
                    seen.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
                _ => {}
            }
        }
    });
    let publisher = spawn_publisher(&config, "max", "gw-alerts-order");
    let start = Instant::now();
    while !write_errors_counted(&daemon, "alerts") {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no alert met the full file"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_secs(2));
    let taken = daemon.counter("accepted_samples");
    assert!(
        taken < SAMPLE_ROWS,
        "intake did not wait for the alerts file"
    );
    assert_eq!(
        daemon.counter("alerts"),
        0,
        "alerts counted while not on disk"
    );
    assert_eq!(
        alerts_seen.load(std::sync::atomic::Ordering::Relaxed),
        0,
        "alerts streamed while not on disk"
    );
    std::fs::remove_file(&filler).unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&ok(&publisher.wait_with_output().unwrap())).unwrap();
    assert_eq!(report["samples_confirmed"], SAMPLE_ROWS, "{report}");
    let start = Instant::now();
    while alerts_seen.load(std::sync::atomic::Ordering::Relaxed) == 0 {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no alert streamed after space returned"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_each_sample_once(&daemon.stop(), dir.path(), &out);
}

fn generations(out: &Path, prefix: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let name = p.file_name().unwrap().to_str().unwrap();
            name.starts_with(prefix) && name.ends_with(".bin") && name != "journal.bin"
        })
        .collect();
    v.sort();
    v
}

/// Snapshots (docs/LIVE.md, "Snapshots"): with one every 4,000 samples, a restart after kill -9 loads
/// the newest snapshot and replays only the journal after it; a damaged newest snapshot falls back to
/// the one before (recorded in journal_faults.jsonl); a SIGTERM restart replays nothing; covered
/// journal files are deleted; and the end is still the replay's, every sample once. A changed config
/// does not load the snapshot and, with the journal files it would need deleted, records the
/// discontinuity. At 8111aae every restart replayed the whole journal, which grew without end.
#[test]
fn restarts_load_the_newest_snapshot_and_replay_only_the_journal_after_it() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(
        dir.path(),
        "snapshots",
        "snapshot_every_samples = 4000\njournal_keep_days = 0\n",
    );
    let out = dir.path().join("live");
    let first = Daemon::start(&config, &out, &[]);
    let publisher = spawn_publisher(&config, "4000/s", "gw-snapshots");
    first.wait_for("snapshots_written", 3);
    first.wait_for("journal_samples", SAMPLE_ROWS / 2);
    first.kill();
    let snapshots = generations(&out, "snapshot.");
    assert_eq!(snapshots.len(), 2, "the newest two are kept: {snapshots:?}");
    let journals = generations(&out, "journal.");
    // One, or two when the kill fell between a journal rotation and its snapshot.
    assert!(
        journals.len() <= 2,
        "only what the fallback needs: {journals:?}"
    );

    // The newest snapshot damaged: the one before it, and two journal files, bring the state back.
    let newest = snapshots.last().unwrap();
    let mut bytes = std::fs::read(newest).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x40;
    std::fs::write(newest, &bytes).unwrap();
    let second = Daemon::start(&config, &out, &[]);
    let restored = second.counter("snapshot_restored_samples");
    let replayed = second.counter("journal_replayed_samples");
    assert!(restored >= 8000, "restored {restored}");
    assert!(replayed < 3 * 4000, "replayed {replayed}");
    let faults = std::fs::read_to_string(out.join("journal_faults.jsonl")).unwrap();
    assert!(faults.contains("snapshot_unusable"), "{faults}");

    let report: serde_json::Value =
        serde_json::from_str(&ok(&publisher.wait_with_output().unwrap())).unwrap();
    assert_eq!(report["samples_confirmed"], SAMPLE_ROWS, "{report}");
    second.wait_for("journal_samples", SAMPLE_ROWS);
    second.stop();
    // Stopped with SIGTERM: the last snapshot covers everything.
    let third = Daemon::start(&config, &out, &[]);
    assert_eq!(third.counter("journal_replayed_samples"), 0);
    assert_eq!(third.counter("snapshot_restored_samples"), SAMPLE_ROWS);
    let run = third.stop();
    assert_each_sample_once(&run, dir.path(), &out);
    assert_eq!(summary_of(&out), summary_of(&dir.path().join("replay")));

    // Another analysis config: the snapshot is not used, and the journal it would need is gone.
    let changed =
        std::fs::read_to_string(&config).unwrap() + "[thresholds]\ncritical_factor = 1.3\n";
    let changed_config = dir.path().join("changed.toml");
    std::fs::write(&changed_config, changed).unwrap();
    let fourth = Daemon::start(&changed_config, &out, &[]);
    assert_eq!(fourth.counter("snapshot_restored_samples"), 0);
    fourth.stop();
    let faults = std::fs::read_to_string(out.join("journal_faults.jsonl")).unwrap();
    assert!(faults.contains("discontinuity"), "{faults}");
}

/// alerts.jsonl, rejected.csv and ingest_gaps.jsonl rotate (`live.log_rotate_mb`, and a new UTC day)
/// and their old parts are deleted (`live.log_keep_days`); a restart after kill -9 and the feed read
/// across the parts. A restart takes the alert ids to skip only from the snapshot's place in the log on.
/// At 8111aae the files grew without bound: one alerts.jsonl, never rotated or pruned.
#[test]
fn logs_rotate_and_a_restart_and_the_feed_read_across_their_parts() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(
        dir.path(),
        "log-rotation",
        "snapshot_every_samples = 4000\nlog_rotate_mb = 0.03\nlog_keep_days = 90\n",
    );
    let out = dir.path().join("live");
    std::fs::create_dir_all(&out).unwrap();
    // A gap record from two days ago: its file is rotated at the daemon's first look.
    let old_gaps = out.join("ingest_gaps.jsonl");
    std::fs::write(&old_gaps, "{\"kind\":\"ingest_gap\",\"id\":\"old\"}\n").unwrap();
    std::fs::File::options()
        .write(true)
        .open(&old_gaps)
        .unwrap()
        .set_modified(std::time::SystemTime::now() - Duration::from_secs(2 * 86_400))
        .unwrap();

    let first = Daemon::start(&config, &out, &[]);
    let publisher = spawn_publisher(&config, "4000/s", "gw-log-rotation");
    first.wait_for("snapshots_written", 2);
    first.wait_for("journal_samples", SAMPLE_ROWS / 2);
    first.kill();
    let parts = log_parts(&out, "alerts", "jsonl");
    assert!(!parts.is_empty(), "alerts.jsonl never rotated");
    let gap_parts = log_parts(&out, "ingest_gaps", "jsonl");
    assert_eq!(gap_parts.len(), 1, "{gap_parts:?}");
    assert!(std::fs::read_to_string(&gap_parts[0])
        .unwrap()
        .contains("\"old\""));

    let second = Daemon::start(&config, &out, &[]);
    let report: serde_json::Value =
        serde_json::from_str(&ok(&publisher.wait_with_output().unwrap())).unwrap();
    assert_eq!(report["samples_confirmed"], SAMPLE_ROWS, "{report}");
    second.wait_for("journal_samples", SAMPLE_ROWS);
    // The feed pages through every part as one log, in order.
    let addr = feed_addr(&out);
    let (mut paged, mut url) = (Vec::new(), "/api/alerts?from=0&limit=50".to_string());
    loop {
        let (status, body) = crate::serve::http(&addr, "GET", &url, &[], None);
        assert_eq!(status, 200, "{body}");
        let page: serde_json::Value = serde_json::from_str(&body).unwrap();
        paged.extend(page["alerts"].as_array().unwrap().iter().cloned());
        match page["next"].as_u64() {
            Some(n) => url = format!("/api/alerts?from={n}&limit=50"),
            None => break,
        }
    }
    let run = second.stop();
    let written: Vec<serde_json::Value> = log_lines(&out, "alerts", "jsonl")
        .iter()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert!(log_parts(&out, "alerts", "jsonl").len() >= 3);
    assert_eq!(paged, written);
    assert_each_sample_once(&run, dir.path(), &out);
    assert_eq!(summary_of(&out), summary_of(&dir.path().join("replay")));

    // The oldest part, aged past log_keep_days, is deleted at the next start; the counts, kept in the
    // snapshot, do not depend on it.
    let oldest = log_parts(&out, "alerts", "jsonl").remove(0);
    std::fs::File::options()
        .write(true)
        .open(&oldest)
        .unwrap()
        .set_modified(std::time::SystemTime::now() - Duration::from_secs(100 * 86_400))
        .unwrap();
    Daemon::start(&config, &out, &[]).stop();
    assert!(!oldest.exists());
    assert_eq!(summary_of(&out), summary_of(&dir.path().join("replay")));
}

/// Recordings older than `live.recording_keep_days` are deleted (at 8111aae they stayed for good); newer
/// ones, and the one being written, are kept.
#[test]
fn recordings_older_than_the_keep_days_are_deleted() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(dir.path(), "recording-keep", "recording_keep_days = 30\n");
    let out = dir.path().join("live");
    std::fs::create_dir_all(&out).unwrap();
    let aged = |name: &str, days: u64| {
        let p = out.join(name);
        // Not empty: an empty recording is deleted whatever its age (the next test).
        std::fs::write(&p, b"\x89MCAP0\r\n").unwrap();
        let f = std::fs::File::options().append(true).open(&p).unwrap();
        f.set_modified(std::time::SystemTime::now() - Duration::from_secs(days * 86_400))
            .unwrap();
        p
    };
    let old = aged("recording-20190601T000000Z.mcap", 40);
    let recent = aged("recording-20190620T000000Z.mcap", 10);
    let other = aged("notes-20190601.mcap", 40);
    let daemon = Daemon::start(&config, &out, &[]);
    daemon.stop();
    assert!(!old.exists(), "40 days old");
    assert!(recent.exists() && other.exists());
    let recordings = std::fs::read_dir(&out)
        .unwrap()
        .filter(|e| {
            let name = e.as_ref().unwrap().file_name();
            let name = name.to_str().unwrap();
            name.starts_with("recording-") && name.ends_with(".mcap")
        })
        .count();
    assert_eq!(recordings, 2, "the recent one and this run's");
}

/// A daemon killed before its recording's first chunk leaves an empty `recording-*.mcap` (the header
/// waits in the write buffer); at 0bddbb9 these stayed for good (19 in a tester's folders), for a
/// Foxglove user to open. The next start deletes them, and a graceful stop leaves no empty one.
#[test]
fn a_daemon_killed_before_its_first_chunk_leaves_no_empty_recording() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(dir.path(), "empty-recording", "");
    let out = dir.path().join("live");
    let recordings = || -> Vec<(PathBuf, u64)> {
        std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| {
                let name = p.file_name().unwrap().to_str().unwrap();
                name.starts_with("recording-") && name.ends_with(".mcap")
            })
            .map(|p| {
                let len = std::fs::metadata(&p).unwrap().len();
                (p, len)
            })
            .collect()
    };
    Daemon::start(&config, &out, &[]).kill();
    let left = recordings();
    assert!(
        left.iter().any(|&(_, len)| len == 0),
        "a kill -9 before the first chunk leaves an empty recording: {left:?}"
    );
    let daemon = Daemon::start(&config, &out, &[]);
    daemon.stop();
    let after = recordings();
    assert!(
        !after.is_empty() && after.iter().all(|&(_, len)| len > 0),
        "{after:?}"
    );
}

/// A SIGTERM the moment the daemon says it is up (metrics.addr written) is a graceful stop, exit 0. Before,
/// iceoryx2 installed its signal handler only at the first wait, and a SIGTERM in between killed the
/// daemon with the default action (seen once in CI as a failed stop, status "signal: 15").
/// Four daemons at once, each stopped three times, so that the load widens the window as in CI.
#[test]
fn a_sigterm_right_after_start_is_a_graceful_stop() {
    let runs: Vec<_> = (0..4)
        .map(|i| {
            std::thread::spawn(move || {
                let dir = tempfile::tempdir().unwrap();
                let config = live_config(dir.path(), &format!("early-term-{i}"), "");
                let out = dir.path().join("live");
                for _ in 0..3 {
                    Daemon::start(&config, &out, &[]).stop();
                }
            })
        })
        .collect();
    for r in runs {
        r.join().expect("every stop was graceful");
    }
}

/// Only SIGINT and SIGTERM stop the daemon. At 0bddbb9 a SIGCONT (alone, or after a SIGSTOP), SIGTSTP,
/// SIGUSR1, SIGUSR2, SIGQUIT, SIGURG, SIGTTIN or SIGTTOU ended it with exit 0 ("termination requested"),
/// and SIGHUP and SIGALRM killed it (status 129 and 142): a supervisor with `Restart=on-failure` left it
/// down. Here every signal of the list, a stop and a continue among them, goes to the daemon twice while a
/// publisher streams: the daemon stays up, takes the whole stream once, and stops on SIGTERM with exit 0.
#[test]
fn signals_other_than_int_and_term_leave_the_daemon_running() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(dir.path(), "signals", "");
    let out = dir.path().join("live");
    let mut daemon = Daemon::start(&config, &out, &[]);
    let publisher = spawn_publisher(&config, "8000/s", "gw-signals");
    let signals = [
        "HUP", "ALRM", "CONT", "TSTP", "TTIN", "TTOU", "USR1", "USR2", "QUIT", "URG", "WINCH",
        "PIPE", "CHLD", "STOP", "CONT",
    ];
    for round in 0..2 {
        for name in signals {
            daemon.signal(name);
            std::thread::sleep(Duration::from_millis(60));
            if name == "STOP" {
                continue;
            }
            assert!(
                daemon.child.try_wait().unwrap().is_none(),
                "SIG{name} (round {round}) ended the daemon: {}",
                std::fs::read_to_string(&daemon.stderr).unwrap_or_default()
            );
        }
        // Still serving, and still taking samples.
        let before = daemon.counter("received_samples");
        daemon.wait_for("received_samples", before + 1);
    }
    let report: serde_json::Value =
        serde_json::from_str(&ok(&publisher.wait_with_output().unwrap())).unwrap();
    assert_eq!(report["samples_confirmed"], SAMPLE_ROWS, "{report}");
    assert!(daemon.child.try_wait().unwrap().is_none());
    assert_each_sample_once(&daemon.stop(), dir.path(), &out);
}

/// Signals during the start (the rebuild takes a second or more with a cold calibration cache): found
/// from outside after the fix above, HUP, USR1, USR2, ALRM, VTALRM and PROF killed the daemon before its
/// handlers were in place (129-155), and a TERM was the default kill (143) instead of a graceful stop.
/// Each is sent 150 ms after the spawn, in a new folder with a cold calibration cache (so that the
/// rebuild is under way); the daemon comes up, and a TERM then, or one during the start, is a stop with
/// exit 0.
#[test]
fn signals_during_the_start_do_not_end_the_daemon() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(dir.path(), "start-signals", "");
    let spawn = |out: &Path| {
        crate::common::command()
            .env("XDG_CACHE_HOME", out.with_extension("cache"))
            .args(["run", "--config"])
            .arg(&config)
            .arg("--out")
            .arg(out)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap()
    };
    let kill = |child: &Child, name: &str| {
        assert!(Command::new("kill")
            .args(["-s", name, &child.id().to_string()])
            .status()
            .unwrap()
            .success());
    };
    for (i, name) in ["HUP", "USR1", "USR2", "ALRM", "VTALRM", "PROF"]
        .into_iter()
        .enumerate()
    {
        let out = dir.path().join(format!("live-{i}"));
        let mut child = spawn(&out);
        std::thread::sleep(Duration::from_millis(150));
        kill(&child, name);
        let start = Instant::now();
        while !std::fs::read_to_string(out.join("metrics.addr")).is_ok_and(|a| a.ends_with('\n')) {
            if let Some(status) = child.try_wait().unwrap() {
                panic!("SIG{name} during the start ended the daemon: {status}");
            }
            assert!(start.elapsed() < Duration::from_secs(60), "did not come up");
            std::thread::sleep(Duration::from_millis(20));
        }
        kill(&child, "TERM");
        assert!(child.wait().unwrap().success(), "after SIG{name}");
    }
    let mut child = spawn(&dir.path().join("live-term"));
    std::thread::sleep(Duration::from_millis(150));
    kill(&child, "TERM");
    let status = child.wait().unwrap();
    assert!(status.success(), "a TERM during the start: {status}");
}

/// The feed and /metrics drain side by side at a stop: with a half-sent request head on each (each
/// listener waits its 5 s drain for one), the stop took 10 s at a1b0417, the two drains in turn.
#[test]
fn a_stop_drains_the_feed_and_metrics_side_by_side() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(dir.path(), "drain", "");
    let out = dir.path().join("live");
    let mut daemon = Daemon::start(&config, &out, &[]);
    let half = |addr: &str| {
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        write!(s, "GET /api/orders HTTP/1.1\r\nHost: 127.0.0.1\r\nX-A: b").unwrap();
        s
    };
    let _feed = half(&feed_addr(&out));
    let _metrics = half(&daemon.addr);
    std::thread::sleep(Duration::from_millis(200));
    let t = Instant::now();
    daemon.terminate();
    let took = t.elapsed();
    assert!(took < Duration::from_secs(8), "the stop took {took:?}");
}

/// A publisher killed with -9 mid-stream and started again with `--resume` sends only what the daemon
/// did not confirm: every sample is taken once, none rejected as a repeat.
#[test]
fn a_resumed_publisher_sends_each_sample_once() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(dir.path(), "resume", "");
    let out = dir.path().join("live");
    let daemon = Daemon::start(&config, &out, &[]);
    let mut first = publish(&config, "8000/s")
        .args(["--publisher-id", "gw-resume"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    daemon.wait_for("accepted_samples", SAMPLE_ROWS / 3);
    first.kill().unwrap();
    first.wait().unwrap();
    let report: serde_json::Value = serde_json::from_str(&ok(&publish(&config, "max")
        .args(["--publisher-id", "gw-resume", "--resume"])
        .output()
        .unwrap()))
    .unwrap();
    let skipped = report["samples_skipped_as_confirmed"].as_u64().unwrap();
    assert!(
        (SAMPLE_ROWS / 3..SAMPLE_ROWS).contains(&skipped),
        "{report}"
    );
    assert_eq!(report["samples_confirmed"], SAMPLE_ROWS, "{report}");
    assert_each_sample_once(&daemon.stop(), dir.path(), &out);
}

/// The full buffer of the test above, with the publisher's spool (the default): the dropped batches
/// are sent again when the daemon asks, and none is lost.
#[test]
fn a_full_subscriber_buffer_loses_nothing_with_a_spool() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(
        dir.path(),
        "overflow-spool",
        "subscriber_buffer_batches = 1\npublish_block_timeout_s = 0.0\n",
    );
    let out = dir.path().join("live");
    let daemon = Daemon::start(&config, &out, &[]);
    let report: serde_json::Value =
        serde_json::from_str(&ok(&publish(&config, "max").output().unwrap())).unwrap();
    assert!(
        report["batches_dropped_for_a_subscriber"].as_u64().unwrap() > 0,
        "the buffer overflowed: {report}"
    );
    assert_eq!(report["samples_confirmed"], SAMPLE_ROWS, "{report}");
    assert_each_sample_once(&daemon.stop(), dir.path(), &out);
}

/// Messages the `mcap` Python package reads from an unfinished recording, chunk by chunk, up to the cut;
/// None when the package is missing (CI installs it and sets HAULMON_REQUIRE_PY_MCAP).
fn streamed_messages(path: &Path) -> Option<u64> {
    let script = "import sys\nfrom mcap.stream_reader import StreamReader\nfrom mcap.records import Message\n\
                  n = 0\ntry:\n    for r in StreamReader(open(sys.argv[1], 'rb')).records:\n\
                  \x20       n += isinstance(r, Message)\nexcept Exception:\n    pass\nprint(n)\n";
    if !crate::common::python_module(
        "mcap.stream_reader",
        "HAULMON_REQUIRE_PY_MCAP",
        "pip install mcap",
    ) {
        return None;
    }
    let o = Command::new("python3")
        .args(["-c", script])
        .arg(path)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "python mcap failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).trim().parse().ok()
}

/// A fresh daemon in `dir`, and tests/python/publish_strut_samples.py run against it with `extra`
/// arguments to its end (it must succeed); None where Python's iceoryx2 is missing and not required.
fn python_publisher(dir: &Path, name: &str, extra: &[&str]) -> Option<(Daemon, PathBuf, Output)> {
    if !crate::common::python_module(
        "iceoryx2",
        "HAULMON_REQUIRE_PY_ICEORYX2",
        "pip install iceoryx2==0.10.0",
    ) {
        return None;
    }
    let config = live_config(dir, name, "");
    let prefix = format!("hmtest-{name}-{}", std::process::id());
    let out = dir.join("live");
    let daemon = Daemon::start(&config, &out, &[]);
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/publish_strut_samples.py");
    // Truck index 0 is the first equipment id in sorted order: HT101 in the default fleet.
    let py = Command::new("python3")
        .arg(&script)
        .args([prefix.as_str(), "KUC", "0"])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    Some((daemon, out, py))
}

#[test]
fn a_python_publisher_is_received_and_its_subscriber_gets_the_alert() {
    let dir = tempfile::tempdir().unwrap();
    let Some((daemon, out, py)) = python_publisher(dir.path(), "python", &[]) else {
        return;
    };
    // Samples sent, then the alert kinds the script received on the daemon's alerts service.
    let stdout = String::from_utf8_lossy(&py.stdout).to_string();
    let printed: Vec<&str> = stdout.lines().collect();
    assert_eq!(printed.first(), Some(&"141"), "{stdout}");
    assert!(
        printed
            .get(1)
            .is_some_and(|k| k.split(',').any(|k| k == "rack")),
        "the Python subscriber got the rack alert over iceoryx2: {stdout}"
    );
    daemon.wait_for("received_samples", 141);
    let run = daemon.stop();
    assert_eq!(run["accepted_samples"], 140);
    assert_eq!(run["rejected_samples"], 1);
    let alerts = lines(&out.join("alerts.jsonl"));
    let rack: Vec<serde_json::Value> = alerts
        .iter()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|a| a["kind"] == "rack")
        .collect();
    assert_eq!(rack.len(), 1, "{alerts:?}");
    let a = &rack[0];
    assert_eq!(a["truck"], "HT101");
    assert_eq!(a["peak"], 12000.0);
    assert_eq!(a["start"], "2019-07-01T00:01:00.000Z");
    assert_eq!(a["end"], "2019-07-01T00:01:19.000Z");
    let rejected = lines(&out.join("rejected.csv"));
    assert_eq!(rejected.len(), 2);
    assert!(
        rejected[1].contains("strut pressure cannot be negative"),
        "{}",
        rejected[1]
    );
}

#[test]
fn a_full_subscriber_buffer_is_counted_never_silent() {
    let dir = tempfile::tempdir().unwrap();
    // One batch of buffer and no patience: a max-rate publisher outruns the daemon and must drop. It
    // keeps no spool, as a publisher that cannot resend (the spool's resends are tested below).
    let config = live_config(
        dir.path(),
        "overflow",
        "subscriber_buffer_batches = 1\npublish_block_timeout_s = 0.0\npublisher_spool_samples = 0\n",
    );
    let out = dir.path().join("live");
    let daemon = Daemon::start(&config, &out, &[]);
    // A consumer of the daemon's alerts service, as a dashboard would be.
    use iceoryx2::prelude::*;
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let name = format!("hmtest-overflow-{}/KUC/alerts", std::process::id());
    let alerts = node
        .service_builder(&ServiceName::new(&name).unwrap())
        .publish_subscribe::<[u8]>()
        .open()
        .unwrap()
        .subscriber_builder()
        .buffer_size(1024)
        .create()
        .unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&ok(&publish(&config, "max").output().unwrap())).unwrap();
    let sent = report["samples_sent"].as_u64().unwrap();
    let start = Instant::now();
    while daemon.counter("accepted_samples") + daemon.counter("dropped_samples") < sent {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "samples unaccounted for"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut gaps_published = 0;
    while let Some(s) = alerts.receive().unwrap() {
        let v: serde_json::Value = serde_json::from_slice(s.payload()).unwrap();
        gaps_published += (v["kind"] == "ingest_gap") as usize;
    }
    let run = daemon.stop();
    let dropped_at_source = report["samples_dropped_for_a_subscriber"].as_u64().unwrap();
    assert!(dropped_at_source > 0, "the buffer overflowed: {report}");
    // Every sample is either accepted or counted as dropped by the daemon (a gap in the batch numbers; the
    // publisher's end-of-stream batch reveals drops at the very end), exactly as the publisher counted.
    let accepted = run["accepted_samples"].as_u64().unwrap();
    let dropped = run["dropped_samples"].as_u64().unwrap();
    assert_eq!(dropped, dropped_at_source, "{run} {report}");
    assert_eq!(accepted + dropped, sent, "{run} {report}");
    let gaps: u64 = lines(&out.join("ingest_gaps.jsonl"))
        .iter()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["samples"]
                .as_u64()
                .unwrap()
        })
        .sum();
    assert_eq!(gaps, dropped);
    let gap_lines = lines(&out.join("ingest_gaps.jsonl")).len();
    assert!(gap_lines > 0);
    assert_eq!(
        gaps_published, gap_lines,
        "every gap is also published on the alerts service"
    );
}

/// The file a daemon writes once its feed listens, read when it is there.
fn feed_addr(out: &Path) -> String {
    let start = Instant::now();
    loop {
        if let Ok(a) = std::fs::read_to_string(out.join("feed.addr")) {
            if a.ends_with('\n') {
                return a.trim().to_string();
            }
        }
        assert!(start.elapsed() < Duration::from_secs(60), "no feed.addr");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Milliseconds since 1970 of a `format_utc_ms` time.
fn utc_ms(t: &str) -> i64 {
    t.parse::<jiff::Timestamp>().unwrap().as_millisecond()
}

/// The daemon serves the grader feed itself: an event-stream client gets each alert within 1 s of the
/// batch that closed it being published (the bound below is conservative: it takes the publisher's
/// start as the moment it was spawned, and the event's last sample as the closing one), and the work
/// orders the engine opens as segments cross the threshold, within 1 s as well, with no report in
/// between (the first is due after 10 minutes). One request with an absurd Content-Length costs the
/// metrics listener nothing.
#[test]
fn the_daemon_streams_each_alert_within_a_second_of_its_batch() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(
        dir.path(),
        "feed",
        "[segments]\nwork_order_priority = 0.2\n",
    );
    let out = dir.path().join("live");
    let daemon = Daemon::start(&config, &out, &[]);
    let addr = feed_addr(&out);

    // The metrics listener (8111aae aborted: "memory allocation of 1000000000000000 bytes failed").
    let mut s = std::net::TcpStream::connect(&daemon.addr).unwrap();
    s.write_all(
        b"POST /metrics HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 1000000000000000\r\n\r\n0123456789",
    )
    .unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let mut reply = [0u8; 12];
    let _ = s.read(&mut reply);
    assert!(
        daemon.counter("received_samples") == 0,
        "the daemon still answers"
    );

    let mut sse = std::net::TcpStream::connect(&addr).unwrap();
    write!(sse, "GET /api/events HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
    sse.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<(Instant, String, String)>();
    let reader = std::thread::spawn(move || {
        let mut r = std::io::BufReader::new(sse);
        let mut line = String::new();
        let mut kind = String::new();
        let idle_until = Instant::now() + Duration::from_secs(120);
        while Instant::now() < idle_until {
            line.clear();
            match std::io::BufRead::read_line(&mut r, &mut line) {
                Ok(0) => return,
                Ok(_) => {}
                Err(_) => continue, // read timeout: keep listening
            }
            if let Some(k) = line.strip_prefix("event: ") {
                kind = k.trim().to_string();
            } else if let Some(d) = line.strip_prefix("data: ") {
                if tx
                    .send((Instant::now(), kind.clone(), d.trim().to_string()))
                    .is_err()
                {
                    return;
                }
            }
        }
    });

    let speedup = 10_000.0;
    let spawned = Instant::now();
    let published = publish(&config, &format!("{speedup}x")).output().unwrap();
    assert!(
        published.status.success(),
        "{}",
        String::from_utf8_lossy(&published.stderr)
    );
    std::thread::sleep(Duration::from_millis(1500));
    let events: Vec<(Instant, String, String)> = rx.try_iter().collect();
    let received: Vec<(Instant, String)> = events
        .iter()
        .filter(|e| e.1 == "alert")
        .map(|e| (e.0, e.2.clone()))
        .collect();
    let _ = daemon.stop();
    drop(rx);
    let _ = reader.join();

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let trucks = summary["trucks"].as_array().unwrap();
    let first_ms = trucks
        .iter()
        .map(|t| utc_ms(t["first_sample"].as_str().unwrap()))
        .min()
        .unwrap();
    let last_of = |truck: &str| {
        let t = trucks.iter().find(|t| t["truck"] == truck).unwrap();
        utc_ms(t["last_sample"].as_str().unwrap())
    };
    let by_id: std::collections::HashMap<String, Instant> = received
        .iter()
        .map(|(at, d)| {
            let v: serde_json::Value = serde_json::from_str(d).unwrap();
            (v["id"].as_str().unwrap().to_string(), *at)
        })
        .collect();
    let mut worst = Duration::ZERO;
    let mut checked = 0;
    for l in lines(&out.join("alerts.jsonl")) {
        let v: serde_json::Value = serde_json::from_str(&l).unwrap();
        let end = utc_ms(v["end"].as_str().unwrap());
        if end >= last_of(v["truck"].as_str().unwrap()) {
            continue; // still open at the truck's last sample: closed at shutdown, after the stream
        }
        let at = by_id
            .get(v["id"].as_str().unwrap())
            .unwrap_or_else(|| panic!("alert {} never reached the event stream", v["id"]));
        let due = spawned + Duration::from_secs_f64((end - first_ms) as f64 / 1000.0 / speedup);
        worst = worst.max(at.saturating_duration_since(due));
        checked += 1;
    }
    assert!(checked > 400, "only {checked} alerts checked");

    // Work orders: each one the engine opened reached the stream (in an `orders` list) within 1 s of
    // the batch holding its crossing sample, before the daemon stopped.
    let mut first_seen: std::collections::HashMap<i64, (Instant, i64)> = Default::default();
    for (at, _, data) in events.iter().filter(|e| e.1 == "orders") {
        for o in serde_json::from_str::<serde_json::Value>(data)
            .unwrap()
            .as_array()
            .unwrap()
        {
            let opened = o["opened_ms"].as_i64().unwrap();
            first_seen
                .entry(o["id"].as_i64().unwrap())
                .or_insert((*at, opened));
        }
    }
    assert!(
        first_seen.len() >= 3,
        "orders on the stream: {}",
        first_seen.len()
    );
    let mut worst_order = Duration::ZERO;
    for (at, opened) in first_seen.values() {
        let due = spawned + Duration::from_secs_f64((opened - first_ms) as f64 / 1000.0 / speedup);
        worst_order = worst_order.max(at.saturating_duration_since(due));
    }
    assert!(
        worst_order < Duration::from_secs(1),
        "an order took up to {worst_order:?}"
    );
    assert!(
        worst < Duration::from_secs(1),
        "an alert took up to {worst:?} to reach the stream"
    );
    eprintln!(
        "{checked} alerts; worst publish-to-event bound {worst:?}; {} orders, worst {worst_order:?}",
        first_seen.len()
    );
}

/// The dashboard in headless Chromium against the daemon itself: the sample published into `haulmon
/// run`, whose feed then shows its segments (reports every 0.6 s here), the orders its engine opened and
/// the stream, and takes the crew's click into the daemon's own database; then the grader view's checks
/// (tests/cli/dashboard.rs).
#[test]
fn the_dashboard_runs_against_the_daemon() {
    if !crate::serve::browser_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(
        dir.path(),
        "dash",
        "report_interval_minutes = 0.01\n[segments]\nwork_order_priority = 0.2\n",
    );
    let out = dir.path().join("live");
    let daemon = Daemon::start(&config, &out, &[]);
    let addr = feed_addr(&out);
    ok(&publish(&config, "max").output().unwrap());
    daemon.wait_for("accepted_samples", SAMPLE_ROWS);
    // A report after the last sample: the segments of the whole sample.
    let written = std::fs::metadata(out.join("segments.json")).and_then(|m| m.modified());
    let start = Instant::now();
    while std::fs::metadata(out.join("segments.json"))
        .and_then(|m| m.modified())
        .ok()
        == written.as_ref().ok().copied()
    {
        assert!(start.elapsed() < Duration::from_secs(30), "no report");
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_millis(200));
    let mut s = std::net::TcpStream::connect(&addr).unwrap();
    write!(s, "GET /api/segments HTTP/1.0\r\nHost: {addr}\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    let body = text.split_once("\r\n\r\n").unwrap().1;
    let n = serde_json::from_str::<serde_json::Value>(body)
        .unwrap()
        .as_array()
        .unwrap()
        .len();
    assert!(n > 50, "{n} segments");
    crate::serve::drive_dashboard(&addr, &out.join("orders.sqlite"), n as i64, 0);
    crate::dashboard::drive_grader_view(&addr, "daemon");
    let _ = daemon.stop();
}

/// A broken or hostile publisher (tests/python/publish_strut_samples.py `hostile`): a repeated sequence
/// number, one at u64::MAX and a sample count going back are refused whole, a sample stamped at
/// i64::MAX is rejected as out of range (no plausible year) and one in 2149 as `time_jump`, so the
/// truck's next real sample is still taken. No drop is
/// counted and no counter goes wrong; at 8111aae the i64::MAX sample became the truck's time and the
/// headers made `dropped_samples_total` 18446744073709551614.
#[test]
fn a_hostile_publisher_cannot_corrupt_the_counters_or_poison_a_truck() {
    let dir = tempfile::tempdir().unwrap();
    let Some((daemon, out, py)) = python_publisher(dir.path(), "hostile", &["hostile"]) else {
        return;
    };
    assert_eq!(
        String::from_utf8_lossy(&py.stdout).lines().next(),
        Some("144")
    );
    daemon.wait_for("received_samples", 144);
    daemon.wait_for("rejected_batches", 3);
    assert_eq!(daemon.counter("dropped_samples"), 0);
    assert_eq!(daemon.counter("dropped_batches"), 0);
    let run = daemon.stop();
    assert_eq!(
        (
            run["accepted_samples"].as_u64(),
            run["rejected_samples"].as_u64()
        ),
        (Some(141), Some(3))
    );
    let rejected = lines(&out.join("rejected.csv"));
    assert!(
        rejected.iter().any(|l| l.contains(",time_jump,")),
        "{rejected:?}"
    );
    assert!(
        rejected
            .iter()
            .any(|l| l.contains(",out_of_range,\"`time` = ")),
        "{rejected:?}"
    );
    assert!(
        !rejected.iter().any(|l| l.contains("time_backwards")),
        "{rejected:?}"
    );
    assert!(std::fs::read_to_string(out.join("ingest_gaps.jsonl"))
        .unwrap_or_default()
        .is_empty());
}
