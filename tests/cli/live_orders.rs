//! Work orders from a live stream whose trucks come from several publishers, against replay: the
//! trucks' samples reach the daemon interleaved as the publishers happen to send them, and the orders
//! must not depend on it (docs/SEGMENTS.md "Work orders").

use std::path::Path;
use std::process::Stdio;

use serde_json::Value;

use crate::common::{ok, replay_to, sample_logs};
use crate::live::{live_config, Daemon};

/// An order's segment, opening time and state.
type Opened = (u64, i64, String);

/// `orders list --all --json` of `db`: (segment, opened_ms, state) of each order, and its priority
/// and G(n0) at opening.
fn orders(db: &Path) -> (Vec<Opened>, Vec<(f64, f64)>) {
    let list: Value = serde_json::from_str(&ok(&crate::common::haulmon(&[
        "orders",
        "--db",
        db.to_str().unwrap(),
        "list",
        "--all",
        "--json",
    ])))
    .unwrap();
    let list = list.as_array().unwrap();
    (
        list.iter()
            .map(|o| {
                (
                    o["segment"].as_u64().unwrap(),
                    o["opened_ms"].as_i64().unwrap(),
                    o["state"].as_str().unwrap().to_string(),
                )
            })
            .collect(),
        list.iter()
            .map(|o| {
                (
                    o["priority"].as_f64().unwrap(),
                    o["g_n0_at_open_m3"].as_f64().unwrap(),
                )
            })
            .collect(),
    )
}

/// `haulmon publish LOG --rate RATE` of one truck's log under a stable id, running.
fn spawn_publisher(config: &Path, log: &str, rate: &str, id: usize) -> std::process::Child {
    crate::common::command()
        .args(["publish", log, "--rate", rate, "--wait-s", "60"])
        .args(["--publisher-id", &format!("truck-{id}"), "--config"])
        .arg(config)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Wait for the publishers; the samples they sent, each confirmed.
fn samples_sent(publishers: Vec<std::process::Child>) -> u64 {
    let mut sent = 0;
    for p in publishers {
        let report: Value = serde_json::from_str(&ok(&p.wait_with_output().unwrap())).unwrap();
        assert_eq!(
            report["samples_confirmed"], report["samples_sent"],
            "{report}"
        );
        sent += report["samples_sent"].as_u64().unwrap();
    }
    sent
}

/// Three publishers, one per truck (its first day's log), each paced on its own clock (600x), into one
/// daemon: the work orders it opens are the replay's of the same logs, the same segments opened at the
/// same times (a pass's end), with the same estimates (to 1e-9: the segment report's running sums,
/// which the orders' priority and G(n0) are refreshed from, add the trucks' samples in arrival order).
/// Before the rule judged passes in the order they ended, three publishers opened an order the replay
/// did not (segment 27) and another 551 s later than the replay. A publisher starved of the CPU for a
/// second (the others then send the default 350 samples each at 600x) counts as silent and its passes
/// as late, by design (docs/SEGMENTS.md: the one case where arrival order can change an order): a CI run
/// under a second heavy load saw segment 23's order open 105 s early that way. This test is about the
/// interleaving, so a starved publisher keeps its place here (`work_order_silent_samples` a million).
#[test]
fn three_publishers_one_per_truck_open_the_replay_work_orders() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(
        dir.path(),
        "orders3",
        "[segments]\nwork_order_priority = 0.2\nwork_order_silent_samples = 1000000\n",
    );
    let out = dir.path().join("live");
    let daemon = Daemon::start(&config, &out, &[]);
    let day1: Vec<String> = sample_logs("2019-07-01.csv");
    assert_eq!(day1.len(), 3);
    let publishers: Vec<_> = day1
        .iter()
        .enumerate()
        .map(|(i, log)| spawn_publisher(&config, log, "600x", i))
        .collect();
    let sent = samples_sent(publishers);
    daemon.wait_for("accepted_samples", sent);
    let run = daemon.stop();
    assert_eq!(run["accepted_samples"], sent);

    let replay_db = dir.path().join("replay-orders.db");
    replay_to(&day1, &config, &dir.path().join("replay"), Some(&replay_db));
    let (live, live_values) = orders(&out.join("orders.sqlite"));
    let (replayed, replayed_values) = orders(&replay_db);
    assert!(replayed.len() >= 20, "{replayed:?}");
    assert_eq!(live, replayed);
    for (a, b) in live_values.iter().zip(&replayed_values) {
        for (x, y) in [(a.0, b.0), (a.1, b.1)] {
            assert!((x - y).abs() <= 1e-9 * y.abs(), "{a:?} against {b:?}");
        }
    }
}

/// The same with the daemon killed (as kill -9, by a failpoint) halfway through and started again while
/// the publishers go on: the restart rebuilds the rule's passes in progress and waiting from its
/// snapshot and journal, the publishers resend what it had not confirmed, and the work orders are still
/// the replay's (those that became due while the journal was replayed open with the next report, at
/// the time they became due). At 300x: each publisher resends what it paced while the daemon was down
/// on its own, and a backlog over `work_order_silent_samples` x 2 samples (at 600x, a restart slower
/// than about 2 s, as under load) makes the trucks it kept waiting late (docs/SEGMENTS.md); as above,
/// `work_order_silent_samples` is a million here, so that a slow restart or a starved publisher keeps
/// the trucks' places and the test checks the restart.
#[test]
fn a_daemon_killed_under_three_publishers_opens_the_replay_work_orders() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(
        dir.path(),
        "orders3kill",
        "[segments]\nwork_order_priority = 0.2\nwork_order_silent_samples = 1000000\n",
    );
    let out = dir.path().join("live");
    let day1: Vec<String> = sample_logs("2019-07-01.csv");
    let crashing = Daemon::start(
        &config,
        &out,
        &[("HAULMON_FAILPOINT", "abort-after-journal:8000")],
    );
    let addr = std::fs::read_to_string(out.join("metrics.addr")).unwrap();
    let publishers: Vec<_> = day1
        .iter()
        .enumerate()
        .map(|(i, log)| spawn_publisher(&config, log, "300x", i))
        .collect();
    // The failpoint aborts it: its metrics port closes.
    let start = std::time::Instant::now();
    while std::net::TcpStream::connect(addr.trim()).is_ok() {
        assert!(start.elapsed().as_secs() < 60, "the daemon did not abort");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    drop(crashing);
    let daemon = Daemon::start(&config, &out, &[]);
    assert!(daemon.counter("journal_replayed_samples") >= 8000);
    let sent = samples_sent(publishers);
    daemon.wait_for("journal_samples", sent);
    daemon.stop();

    let replay_db = dir.path().join("replay-orders.db");
    replay_to(&day1, &config, &dir.path().join("replay"), Some(&replay_db));
    let (live, _) = orders(&out.join("orders.sqlite"));
    let (replayed, _) = orders(&replay_db);
    assert!(replayed.len() >= 20, "{replayed:?}");
    assert_eq!(live, replayed);
}

/// Incidents from three publishers, one per truck, paced on their own clocks, against replay: the same
/// records (every line of incidents.jsonl, ids and times included; only the order of different
/// incidents' records in the file may differ), with the default config. The road incident on segment
/// 47 joins two trucks' events: found from outside, live it opened hours earlier than replay (12:17:57
/// against 14:10:05), or as two incidents with other ids, because the layer judged each truck's events
/// as they arrived rather than in time order behind the trucks' watermark.
#[test]
fn three_publishers_one_per_truck_give_the_replay_incidents() {
    let dir = tempfile::tempdir().unwrap();
    let config = live_config(dir.path(), "incidents3", "");
    let out = dir.path().join("live");
    let daemon = Daemon::start(&config, &out, &[]);
    let day1: Vec<String> = sample_logs("2019-07-01.csv");
    let publishers: Vec<_> = day1
        .iter()
        .enumerate()
        .map(|(i, log)| spawn_publisher(&config, log, "600x", i))
        .collect();
    let sent = samples_sent(publishers);
    daemon.wait_for("accepted_samples", sent);
    daemon.stop();
    let replay_dir = dir.path().join("replay");
    replay_to(&day1, &config, &replay_dir, None);
    let lines = |p: &Path| {
        let mut v: Vec<String> = std::fs::read_to_string(p)
            .unwrap()
            .lines()
            .map(str::to_string)
            .collect();
        v.sort();
        v
    };
    let replayed = lines(&replay_dir.join("incidents.jsonl"));
    assert!(
        replayed.iter().any(|l| l.contains("\"cause\":\"road\"")),
        "the sample's day 1 has a road incident"
    );
    let live = lines(&out.join("incidents.jsonl"));
    let only = |a: &[String], b: &[String]| -> Vec<String> {
        a.iter().filter(|l| !b.contains(l)).cloned().collect()
    };
    assert_eq!(
        (only(&live, &replayed), only(&replayed, &live)),
        (vec![], vec![]),
        "live only, replay only"
    );
}
