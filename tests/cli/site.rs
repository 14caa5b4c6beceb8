//! `haulmon site learn` and `segments.site = "learn"`: the road network learned from a synthetic mine's
//! noisy positions against its true centre lines, ids kept when it is learned again, roads that close and
//! open, and a replay of a mine that is not the built-in one.

use std::path::{Path, PathBuf};

use haulmon_core::geodesy::GeodeticOrigin;
use haulmon_core::site::{polyline_length_m, Site};
use serde_json::Value;

use crate::common::{haulmon, ok, replay_to};

/// The network test mine with its changes brought forward: dump A closes and dump B and loading area L3
/// open on day 2, so four days show the network before and after.
fn changing_mine(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("config/mines/network.toml"),
    )
    .unwrap()
    .replace("close_day = 15", "close_day = 2")
    .replace("open_day = 15", "open_day = 2")
    .replace("open_day = 8", "open_day = 2");
    let p = dir.join("mine.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// Eight trucks, four days of eight hours.
fn synth(dir: &Path) -> PathBuf {
    let logs = dir.join("logs");
    let mine = changing_mine(dir);
    ok(&haulmon(&[
        "synth",
        "--site",
        mine.to_str().unwrap(),
        "--trucks",
        "8",
        "--days",
        "4",
        "--hours",
        "8",
        "--out",
        logs.to_str().unwrap(),
    ]));
    logs
}

/// Log files of the given days (from 1).
fn days(logs: &Path, days: &[u32]) -> Vec<String> {
    let mut files: Vec<String> = std::fs::read_dir(logs)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            days.iter()
                .any(|d| name.ends_with(&format!("2019-07-0{d}.csv")))
        })
        .map(|p| p.display().to_string())
        .collect();
    files.sort();
    files
}

/// The true centre lines (truth/centre_lines.csv) of the routes open on any of `days` (from 0).
fn truth(logs: &Path, days: &[u32]) -> Vec<Vec<[f64; 2]>> {
    let text = std::fs::read_to_string(logs.join("truth/centre_lines.csv")).unwrap();
    let mut lines: Vec<(String, bool, Vec<[f64; 2]>)> = Vec::new();
    for row in text.lines().skip(1) {
        let f: Vec<&str> = row.split(',').collect();
        let open = |d: u32| {
            f[5].parse::<u32>().map_or(true, |o| d >= o)
                && f[6].parse::<u32>().map_or(true, |c| d < c)
        };
        let p = [f[2].parse().unwrap(), f[3].parse().unwrap()];
        match lines.last_mut() {
            Some(l) if l.0 == f[0] => l.2.push(p),
            _ => lines.push((f[0].to_string(), days.iter().any(|&d| open(d)), vec![p])),
        }
    }
    lines.into_iter().filter(|l| l.1).map(|l| l.2).collect()
}

fn distance_to(p: [f64; 2], line: &[[f64; 2]]) -> f64 {
    line.windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let t =
                (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
            (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
        })
        .fold(f64::INFINITY, f64::min)
}

/// Points every 5 m along a polyline.
fn every_5m(line: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut out = vec![line[0]];
    for w in line.windows(2) {
        let len = (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
        let n = (len / 5.0).ceil().max(1.0) as usize;
        for k in 1..=n {
            let f = k as f64 / n as f64;
            out.push([
                w[0][0] + f * (w[1][0] - w[0][0]),
                w[0][1] + f * (w[1][1] - w[0][1]),
            ]);
        }
    }
    out
}

fn read_site(path: &Path) -> Site {
    Site::parse(&std::fs::read_to_string(path).unwrap(), "learned").unwrap()
}

fn active_lines(site: &Site) -> Vec<Vec<[f64; 2]>> {
    site.roads
        .iter()
        .filter(|r| !r.retired)
        .map(|r| r.points.iter().map(|p| [p[0], p[1]]).collect())
        .collect()
}

/// The learned centre lines against the truth: every learned point near a true road (mean within 5 m,
/// 95 % within 15 m), and every true road learned (80 % of it within 15 m of a learned road).
fn assert_matches_truth(site: &Site, truth: &[Vec<[f64; 2]>], what: &str) {
    let learned = active_lines(site);
    let mut d: Vec<f64> = learned
        .iter()
        .flat_map(|l| every_5m(l))
        .map(|p| {
            truth
                .iter()
                .map(|t| distance_to(p, t))
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    d.sort_by(f64::total_cmp);
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    let p95 = d[d.len() * 95 / 100];
    assert!(
        mean <= 5.0 && p95 <= 15.0,
        "{what}: learned roads lie {mean:.1} m (p95 {p95:.1} m) from the truth"
    );
    let mut worst_share: f64 = 1.0;
    for t in truth {
        let pts = every_5m(t);
        let near = pts
            .iter()
            .filter(|p| learned.iter().any(|l| distance_to(**p, l) <= 15.0))
            .count();
        let share = near as f64 / pts.len() as f64;
        assert!(
            share >= 0.8,
            "{what}: only {:.0} % of a true road learned",
            share * 100.0
        );
        worst_share = worst_share.min(share);
    }
    eprintln!(
        "{what}: learned roads {mean:.2} m from the truth on average, p95 {p95:.2} m; the least \
         learned true road {:.1} % covered",
        worst_share * 100.0
    );
}

fn learn(files: &[String], out: &Path, extra: &[&str]) -> String {
    let mut args = vec!["site", "learn"];
    args.extend(files.iter().map(|s| s.as_str()));
    args.extend(["--out", out.to_str().unwrap()]);
    args.extend(extra);
    ok(&haulmon(&args))
}

fn summary_road(out: &Path) -> Value {
    let s: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    s["road"].clone()
}

#[test]
fn a_network_is_learned_from_noisy_positions_and_keeps_its_ids_when_roads_close_and_open() {
    let dir = tempfile::tempdir().unwrap();
    let logs = synth(dir.path());

    // Days 1 and 2: ore and waste A.
    let first = dir.path().join("first.toml");
    let printed = learn(
        &days(&logs, &[1, 2]),
        &first,
        &[
            "--geojson",
            dir.path().join("first.geojson").to_str().unwrap(),
        ],
    );
    assert!(printed.contains("a fresh network"), "{printed}");
    let n1 = read_site(&first);
    assert_matches_truth(&n1, &truth(&logs, &[0, 1]), "days 1-2");
    // Loading areas L1, L2 and dumps at the crusher and dump A.
    let kinds: Vec<&str> = n1.areas.iter().map(|a| a.kind.as_str()).collect();
    assert_eq!(
        kinds.iter().filter(|k| **k == "loading").count(),
        2,
        "{:?}",
        n1.areas
    );
    assert_eq!(
        kinds.iter().filter(|k| **k == "dump").count(),
        2,
        "{:?}",
        n1.areas
    );
    assert!(
        n1.roads.iter().any(|r| r.kind.as_str() == "ramp"),
        "the ramp is a ramp"
    );
    let geo: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("first.geojson")).unwrap())
            .unwrap();
    assert_eq!(geo["type"], "FeatureCollection");

    // The same days again against the first file: nothing changes.
    let again = dir.path().join("again.toml");
    learn(
        &days(&logs, &[1, 2]),
        &again,
        &["--previous", first.to_str().unwrap()],
    );
    assert_eq!(read_site(&again).roads, n1.roads);

    // Days 1-4 against the first file: the first roads, all still driven, keep their ids and segments.
    let longer = dir.path().join("longer.toml");
    learn(
        &days(&logs, &[1, 2, 3, 4]),
        &longer,
        &["--previous", first.to_str().unwrap()],
    );
    let n14 = read_site(&longer);
    for (a, b) in n1.roads.iter().zip(&n14.roads) {
        assert_eq!((&a.id, a.segments, b.retired), (&b.id, b.segments, false));
    }
    assert!(n14.roads.len() > n1.roads.len());

    // Days 3 and 4: dump A closed, dump B and L3 open.
    let second = dir.path().join("second.toml");
    let printed = learn(
        &days(&logs, &[3, 4]),
        &second,
        &["--previous", first.to_str().unwrap()],
    );
    let n2 = read_site(&second);
    assert_matches_truth(&n2, &truth(&logs, &[2, 3]), "days 3-4");
    // Every first road is still there, in its place, with its id and segment count.
    assert!(n2.roads.len() > n1.roads.len(), "{printed}");
    for (a, b) in n1.roads.iter().zip(&n2.roads) {
        assert_eq!((&a.id, a.segments), (&b.id, b.segments));
    }
    // Exactly one retired (the road to dump A), and new roads numbered after the first file's.
    let retired: Vec<&str> = n2
        .roads
        .iter()
        .filter(|r| r.retired)
        .map(|r| r.id.as_str())
        .collect();
    assert_eq!(retired.len(), 1, "{printed}");
    let dump_a = n2.roads.iter().find(|r| r.retired).unwrap();
    let far_end = dump_a
        .points
        .iter()
        .map(|p| (p[0] - 3500.0).hypot(p[1] - 600.0))
        .fold(f64::INFINITY, f64::min);
    assert!(
        far_end < 60.0,
        "the retired road is not dump A's: {printed}"
    );
    let last = n1.roads.last().unwrap().id[1..].parse::<u32>().unwrap();
    for r in &n2.roads[n1.roads.len()..] {
        assert!(r.id[1..].parse::<u32>().unwrap() > last);
        assert!(polyline_length_m(&r.points) >= 60.0);
    }

    // A replay of days 3-4 on the learned file matches nearly every moving sample to a road.
    let config = dir.path().join("config.toml");
    std::fs::write(
        &config,
        format!("[segments]\nsite = {:?}\n", second.display().to_string()),
    )
    .unwrap();
    let out = dir.path().join("replay");
    replay_to(&days(&logs, &[3, 4]), &config, &out, None);
    let road = summary_road(&out);
    let share = road["unmatched_share"].as_f64().unwrap();
    eprintln!("replay of days 3-4 on the learned network: {share} of moving samples unmatched");
    assert!(
        share <= 0.02,
        "{share} of the moving samples match no road: {road}"
    );
}

#[test]
fn replay_learns_the_network_of_a_mine_that_is_not_the_built_in_one() {
    let dir = tempfile::tempdir().unwrap();
    let logs = synth(dir.path());
    let files = days(&logs, &[1, 2]);
    // On the built-in site nothing of this mine matches.
    let out = dir.path().join("builtin");
    let config = dir.path().join("builtin.toml");
    std::fs::write(&config, "").unwrap();
    replay_to(&files, &config, &out, None);
    let share = summary_road(&out)["unmatched_share"].as_f64().unwrap();
    assert!(share > 0.5, "{share}");
    // With segments.site = "learn" the replay learns the roads first, and writes them beside its outputs.
    let config = dir.path().join("learn.toml");
    std::fs::write(&config, "[segments]\nsite = \"learn\"\n").unwrap();
    let out = dir.path().join("learn");
    replay_to(&files, &config, &out, None);
    let share = summary_road(&out)["unmatched_share"].as_f64().unwrap();
    assert!(share <= 0.02, "{share}");
    let segments: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("segments.json")).unwrap()).unwrap();
    let on_roads = segments
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["road"].is_string())
        .count();
    assert!(on_roads > 50, "{on_roads} segments on learned roads");
    let learned = std::fs::read_to_string(out.join("site.learned.toml")).unwrap();
    assert!(out.join("site.learned.geojson").exists());
    crate::common::assert_only_replay_outputs(&out);
    // Replayed again into the same folder, the network is the previous one: the same roads and ids.
    replay_to(&files, &config, &out, None);
    assert_eq!(
        read_site(&out.join("site.learned.toml")).roads,
        Site::parse(&learned, "first").unwrap().roads
    );

    // Learned again every two days, the replay of all four days analyses days 3-4 on their own roads:
    // the road to dump A retires with its history, the new roads get segments and passes.
    let config = dir.path().join("relearn.toml");
    std::fs::write(
        &config,
        "[segments]\nsite = \"learn\"\n[roads]\nrelearn_days = 2.0\n",
    )
    .unwrap();
    let out = dir.path().join("relearn");
    replay_to(&days(&logs, &[1, 2, 3, 4]), &config, &out, None);
    let share = summary_road(&out)["unmatched_share"].as_f64().unwrap();
    assert!(share <= 0.02, "{share}");
    let changes = std::fs::read_to_string(out.join("road_changes.jsonl")).unwrap();
    let changes: Vec<Value> = changes
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let later: Vec<&Value> = changes
        .iter()
        .filter(|c| c["from"].as_str().unwrap() >= "2019-07-03")
        .collect();
    let retired: Vec<&str> = later
        .iter()
        .filter(|c| c["change"] == "retired")
        .map(|c| c["road"].as_str().unwrap())
        .collect();
    let new: Vec<&str> = later
        .iter()
        .filter(|c| c["change"] == "new")
        .map(|c| c["road"].as_str().unwrap())
        .collect();
    assert_eq!(retired.len(), 1, "{changes:?}");
    assert!(new.len() >= 2, "{changes:?}");
    let segments: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("segments.json")).unwrap()).unwrap();
    let passes = |road: &str| -> u64 {
        segments
            .as_array()
            .unwrap()
            .iter()
            .filter(|s| s["road"] == road)
            .map(|s| s["passes"].as_u64().unwrap())
            .sum()
    };
    assert!(passes(retired[0]) > 0, "the retired road keeps its history");
    assert!(segments
        .as_array()
        .unwrap()
        .iter()
        .any(|s| s["road"] == retired[0] && s["retired"] == true));
    for id in &new {
        assert!(passes(id) > 0, "new road {id} has no passes");
    }

    // A window with too few samples to show a road (three rows a week later) keeps the network before it.
    let day1 = days(&logs, &[1]).into_iter().next().unwrap();
    let text = std::fs::read_to_string(&day1).unwrap();
    let late: Vec<String> = text
        .lines()
        .take(4)
        .map(|l| l.replace("2019-07-01", "2019-07-10"))
        .collect();
    let late_log = dir.path().join("late.csv");
    std::fs::write(&late_log, late.join("\n") + "\n").unwrap();
    let mut files = days(&logs, &[1, 2]);
    files.push(late_log.display().to_string());
    let out = dir.path().join("sparse");
    replay_to(&files, &config, &out, None);
    let changes = std::fs::read_to_string(out.join("road_changes.jsonl")).unwrap();
    assert!(
        !changes.contains("2019-07-09") && !changes.contains("2019-07-1"),
        "{changes}"
    );

    // A stream cannot be read twice: a clear error, not a replay of nothing.
    let o = haulmon(&[
        "replay",
        "-",
        "--config",
        config.to_str().unwrap(),
        "--out",
        dir.path().join("stream").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("is a stream"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    // `config check` accepts the value (replay makes the site; the daemon refuses it, a unit test).
    let o = haulmon(&["config", "check", config.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// One publisher's logs into the daemon, all of them confirmed; at 100,000 samples/s, so the daemon
/// snapshots mid-stream.
fn publish_days(config: &Path, files: &[String], id: &str) {
    let o = crate::common::command()
        .arg("publish")
        .args(files)
        .args(["--rate", "100000/s", "--batch", "1024", "--wait-s", "30"])
        .args(["--publisher-id", id, "--config"])
        .arg(config)
        .output()
        .unwrap();
    let report: Value = serde_json::from_str(&ok(&o)).unwrap();
    assert_eq!(
        report["samples_confirmed"], report["samples_sent"],
        "{report}"
    );
}

fn http_get(addr: &str, path: &str) -> String {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    write!(s, "GET {path} HTTP/1.0\r\nHost: {addr}\r\n\r\n").unwrap();
    let mut text = String::new();
    s.read_to_string(&mut text).unwrap();
    text.split_once("\r\n\r\n").unwrap().1.to_string()
}

fn network_files(out: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(out.join("networks"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    names.sort();
    names
}

/// What a rebuild must give back: the segment report and the summary (without its inputs and times).
fn analysis_of(out: &Path) -> (String, Value) {
    let mut summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    summary["inputs"] = Value::Null;
    (
        std::fs::read_to_string(out.join("segments.json")).unwrap(),
        summary,
    )
}

/// `segments.site = "learn"` in the daemon (#20): the network is learned from the live stream, off the
/// ingest thread: first from the first hours' traces, then from each day's (`relearn_days = 1`) when
/// the day ends. Restarts rebuild the same analysis from the network files and the snapshot (traces
/// included), from the newest snapshot, an older one or none; the day the mine changes retires the
/// closed road and adds the new ones, ids kept; the feed serves the network. Before, the daemon refused
/// `segments.site = "learn"`.
#[test]
fn the_daemon_learns_the_network_from_the_stream_and_a_restart_keeps_it() {
    let dir = tempfile::tempdir().unwrap();
    let logs = synth(dir.path());
    let config = crate::live::live_config(
        dir.path(),
        "roads",
        "snapshot_every_samples = 50000\njournal_keep_days = 30\n\
         [segments]\nsite = \"learn\"\n[roads]\nrelearn_days = 1.0\nfirst_learn_hours = 1.0\n",
    );
    let out = dir.path().join("live");
    let first = crate::live::Daemon::start(&config, &out, &[]);
    publish_days(&config, &days(&logs, &[1, 2]), "gw-days-1-2");
    // The day-2 window is open: the first hours' network and day 1's are in force by now (their
    // learns finish between batches, or at the next housekeeping tick).
    let start = std::time::Instant::now();
    while first.counter("road_learns") < 2 {
        assert!(start.elapsed().as_secs() < 60, "no second network");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    first.stop();
    let taken = network_files(&out);
    assert_eq!(taken.len(), 2, "{taken:?}");
    let day_1 = read_site(&out.join("site.learned.toml"));
    assert_matches_truth(&day_1, &truth(&logs, &[0]), "the daemon, day 1");
    let before = analysis_of(&out);
    let passes: u64 = serde_json::from_str::<Value>(&before.0)
        .unwrap()
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["passes"].as_u64().unwrap())
        .sum();
    assert!(passes > 1000, "{passes} passes on the learned segments");
    // The samples before the first network (journaled before it: its file's index) match no road;
    // after it, next to none.
    let first_index: f64 = taken[0][1..17].parse().unwrap();
    let road = &before.1["road"];
    let (matched, unmatched) = (
        road["matched"].as_f64().unwrap(),
        road["unmatched"].as_f64().unwrap(),
    );
    assert!(
        unmatched <= first_index + 0.02 * matched,
        "{road}, the first network from sample {first_index}"
    );
    eprintln!(
        "the daemon, days 1-2: {} of {} moving samples unmatched, {first_index} before the first \
         network",
        unmatched,
        matched + unmatched
    );

    // Rebuilt from every journal file, no snapshot: the same analysis, no network learned again.
    let snapshots: Vec<PathBuf> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            p.file_name()
                .unwrap()
                .to_string_lossy()
                .starts_with("snapshot.")
        })
        .collect();
    assert!(snapshots.len() >= 2, "{snapshots:?}");
    let hidden = dir.path().join("snapshots");
    std::fs::create_dir(&hidden).unwrap();
    for p in &snapshots {
        std::fs::rename(p, hidden.join(p.file_name().unwrap())).unwrap();
    }
    let rebuilt = crate::live::Daemon::start(&config, &out, &[]);
    assert_eq!(rebuilt.counter("snapshot_restored_samples"), 0);
    rebuilt.stop();
    assert_eq!(network_files(&out), taken);
    assert!(analysis_of(&out) == before, "rebuilt from the journal");

    // From the older of the two snapshots (mid-stream: traces of an open window), then the journal.
    for p in std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().path()) {
        if p.file_name()
            .unwrap()
            .to_string_lossy()
            .starts_with("snapshot.")
        {
            std::fs::remove_file(p).unwrap();
        }
    }
    let mut kept: Vec<PathBuf> = snapshots.clone();
    kept.sort();
    let older = &kept[kept.len() - 2];
    std::fs::rename(hidden.join(older.file_name().unwrap()), older).unwrap();
    let from_older = crate::live::Daemon::start(&config, &out, &[]);
    assert!(from_older.counter("snapshot_restored_samples") > 0);
    assert!(from_older.counter("journal_replayed_samples") > 0);
    // kill -9 this time: the next start rebuilds from the snapshot the stop did not write.
    from_older.kill();
    let second = crate::live::Daemon::start(&config, &out, &[]);
    assert_eq!(network_files(&out), taken);

    // Days 3 and 4: the mine changed on day 3, and day 3's network (learned when day 4 begins) retires
    // the road to dump A and adds those to dump B and from L3, the first roads keeping their ids.
    publish_days(&config, &days(&logs, &[3, 4]), "gw-days-3-4");
    let start = std::time::Instant::now();
    while network_files(&out).len() < 4 {
        assert!(start.elapsed().as_secs() < 60, "no network from day 3");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // The feed serves the network in force.
    let feed = std::fs::read_to_string(out.join("feed.addr")).unwrap();
    let served: Value = serde_json::from_str(&http_get(feed.trim(), "/api/roads.geojson")).unwrap();
    second.stop();
    let day_3 = read_site(&out.join("site.learned.toml"));
    assert_matches_truth(&day_3, &truth(&logs, &[2]), "the daemon, day 3");
    for road in &day_1.roads {
        let again = day_3
            .roads
            .iter()
            .find(|r| r.id == road.id)
            .unwrap_or_else(|| {
                panic!(
                    "{} gone: {}",
                    road.id,
                    std::fs::read_to_string(out.join("road_changes.jsonl")).unwrap()
                )
            });
        assert_eq!(again.segments, road.segments, "{}", road.id);
    }
    let changes = std::fs::read_to_string(out.join("road_changes.jsonl")).unwrap();
    let retired = changes
        .lines()
        .filter(|l| l.contains("\"retired\""))
        .count();
    let new_later = changes
        .lines()
        .filter(|l| l.contains("\"new\"") && l.contains("2019-07-04"))
        .count();
    assert_eq!(retired, 1, "{changes}");
    assert!(new_later >= 2, "{changes}");
    assert_eq!(day_3.roads.iter().filter(|r| r.retired).count(), 1);
    let lines = served["features"]
        .as_array()
        .unwrap_or_else(|| panic!("{served}"))
        .iter()
        .filter(|f| f["geometry"]["type"] == "LineString")
        .count();
    assert_eq!(lines, day_3.roads.len(), "{served}");
}

/// The test mine's logs with latitude and longitude instead of x/y/z: the mine-grid position taken as
/// metres east and north of `origin` (a Pilbara pit), to 1e-7 degrees (1 cm) as a GPS export writes
/// them, in columns named `latitude` and `longitude`.
fn geodetic_logs(files: &[String], to: &Path, origin: &GeodeticOrigin) -> Vec<String> {
    std::fs::create_dir_all(to).unwrap();
    files
        .iter()
        .map(|f| {
            let text = std::fs::read_to_string(f).unwrap();
            let mut lines = text.lines();
            let header: Vec<&str> = lines.next().unwrap().split(',').collect();
            let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
            let (x, y, z) = (col("x_m"), col("y_m"), col("z_m"));
            let keep = |row: &[&str]| -> Vec<String> {
                (0..row.len())
                    .filter(|&i| i != x && i != y && i != z)
                    .map(|i| row[i].to_string())
                    .collect()
            };
            let mut out = keep(&header).join(",") + ",latitude,longitude\n";
            for line in lines {
                let row: Vec<&str> = line.split(',').collect();
                let mut fields = keep(&row);
                match (row[x].parse::<f64>(), row[y].parse::<f64>()) {
                    (Ok(e), Ok(n)) => {
                        let (lat, lon) = origin.to_geodetic(e, n);
                        fields.extend([format!("{lat:.7}"), format!("{lon:.7}")]);
                    }
                    _ => fields.extend([String::new(), String::new()]),
                }
                out += &(fields.join(",") + "\n");
            }
            let p = to.join(Path::new(f).file_name().unwrap());
            std::fs::write(&p, out).unwrap();
            p.display().to_string()
        })
        .collect()
}

/// Passes counted on the segments of learned roads (`[[roads]]`) in a replay's segments.json.
fn passes_on_learned_roads(out: &Path) -> u64 {
    let segments: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("segments.json")).unwrap()).unwrap();
    segments
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| s["road"].is_string())
        .map(|s| s["passes"].as_u64().unwrap())
        .sum()
}

/// A learned site's roads in the plane of `pit` (where the test mine's truth is).
fn in_plane_of(site: &Site, pit: &GeodeticOrigin) -> Site {
    let origin = site.geodetic_origin.expect("a geodetic origin");
    let mut moved = site.clone();
    for p in moved.roads.iter_mut().flat_map(|r| r.points.iter_mut()) {
        [p[0], p[1]] = pit.from_plane_of(&origin, p[0], p[1]);
    }
    moved
}

const PIT: GeodeticOrigin = GeodeticOrigin {
    lat_deg: -23.36,
    lon_deg: 119.73,
};

/// `[log.columns]` of [`geodetic_logs`].
const GEODETIC_COLUMNS: &str =
    "[log.columns]\nx = \"\"\ny = \"\"\nz = \"\"\nlat = \"latitude\"\nlon = \"longitude\"\n";

/// A mine whose logs give latitude and longitude (#20: before, only x/y positions were learned, and such
/// a log got no road network, no segments, and its samples were counted as having no position): `site
/// learn` sets a geodetic origin near the first sample and learns the roads in its plane, as close to the
/// truth as from x/y; replay with `segments.site = "learn"` matches its samples to them and writes the
/// GeoJSON in longitude and latitude.
#[test]
fn a_mine_that_logs_latitude_and_longitude_gets_its_network_and_segments() {
    let dir = tempfile::tempdir().unwrap();
    let logs = synth(dir.path());
    let pit = PIT;
    let files = geodetic_logs(&days(&logs, &[1, 2]), &dir.path().join("geo"), &pit);
    let columns = GEODETIC_COLUMNS;
    let config = dir.path().join("geo.toml");
    std::fs::write(&config, columns).unwrap();

    let site_file = dir.path().join("geo-site.toml");
    let mut args = vec!["--config", config.to_str().unwrap()];
    let geojson = dir.path().join("geo-site.geojson");
    args.extend(["--geojson", geojson.to_str().unwrap()]);
    learn(&files, &site_file, &args);
    let text = std::fs::read_to_string(&site_file).unwrap();
    assert!(text.contains("[geodetic_origin]"), "{text}");
    let site = read_site(&site_file);
    let origin = site.geodetic_origin.expect("an origin");
    assert!(
        (origin.lat_deg - pit.lat_deg).abs() < 0.05 && (origin.lon_deg - pit.lon_deg).abs() < 0.05,
        "{origin:?}"
    );
    assert_matches_truth(
        &in_plane_of(&site, &pit),
        &truth(&logs, &[0, 1]),
        "learned from lat/lon",
    );
    let geo: Value = serde_json::from_str(&std::fs::read_to_string(&geojson).unwrap()).unwrap();
    let first = &geo["features"][0]["geometry"]["coordinates"][0];
    let (lon, lat) = (first[0].as_f64().unwrap(), first[1].as_f64().unwrap());
    assert!(
        (lon - pit.lon_deg).abs() < 0.1 && (lat - pit.lat_deg).abs() < 0.1,
        "GeoJSON in longitude, latitude: {first}"
    );

    // Replay learns the same way and matches the lat/lon samples to the roads.
    let config = dir.path().join("geo-learn.toml");
    std::fs::write(&config, format!("{columns}[segments]\nsite = \"learn\"\n")).unwrap();
    let out = dir.path().join("geo-learn");
    replay_to(&files, &config, &out, None);
    let road = summary_road(&out);
    let share = road["unmatched_share"].as_f64().unwrap();
    assert!(share <= 0.02, "{road}");
    let passes = passes_on_learned_roads(&out);
    // The same logs with x/y give the passes to compare with.
    let grid_config = dir.path().join("grid-learn.toml");
    std::fs::write(&grid_config, "[segments]\nsite = \"learn\"\n").unwrap();
    let grid_out = dir.path().join("grid-learn");
    replay_to(&days(&logs, &[1, 2]), &grid_config, &grid_out, None);
    let grid_passes = passes_on_learned_roads(&grid_out);
    eprintln!(
        "lat/lon replay: unmatched share {share:.4}, {passes} passes on learned roads (x/y: {grid_passes})"
    );
    assert!(
        (passes as f64 - grid_passes as f64).abs() <= 0.03 * grid_passes as f64,
        "passes on learned roads: {passes} from lat/lon, {grid_passes} from x/y"
    );
    let geo: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("segments.geojson")).unwrap())
            .unwrap();
    let first = &geo["features"][0]["geometry"]["coordinates"][0];
    assert!(
        (first[0].as_f64().unwrap() - pit.lon_deg).abs() < 0.1,
        "{first}"
    );

    // On a site without a geodetic origin (the built-in one) the samples cannot be placed: counted and
    // warned about, not matched.
    let out = dir.path().join("geo-builtin");
    let config = dir.path().join("geo-builtin.toml");
    std::fs::write(&config, columns).unwrap();
    replay_to(&files, &config, &out, None);
    let share = summary_road(&out)["unmatched_share"].as_f64().unwrap();
    assert!(share > 0.5, "{share}");
}

/// The daemon learns a lat/lon mine's network from the stream as replay does (#20): the traces set the
/// origin, the network files carry it, the samples match the learned roads, and a restart from the
/// snapshot (the traces' origin in it) gives the same analysis.
#[test]
fn the_daemon_learns_a_latitude_and_longitude_mine() {
    let dir = tempfile::tempdir().unwrap();
    let logs = synth(dir.path());
    let files = geodetic_logs(&days(&logs, &[1, 2]), &dir.path().join("geo"), &PIT);
    let config = crate::live::live_config(
        dir.path(),
        "geo-roads",
        &format!(
            "snapshot_every_samples = 50000\n{GEODETIC_COLUMNS}[segments]\nsite = \"learn\"\n\
             [roads]\nrelearn_days = 1.0\nfirst_learn_hours = 1.0\n"
        ),
    );
    let out = dir.path().join("live");
    let daemon = crate::live::Daemon::start(&config, &out, &[]);
    publish_days(&config, &files, "gw-geo");
    let start = std::time::Instant::now();
    while daemon.counter("road_learns") < 2 {
        assert!(start.elapsed().as_secs() < 60, "no second network");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    daemon.stop();
    let day_1 = read_site(&out.join("site.learned.toml"));
    assert_matches_truth(
        &in_plane_of(&day_1, &PIT),
        &truth(&logs, &[0]),
        "the daemon, lat/lon, day 1",
    );
    let before = analysis_of(&out);
    let road = &before.1["road"];
    let (matched, unmatched) = (
        road["matched"].as_f64().unwrap(),
        road["unmatched"].as_f64().unwrap(),
    );
    assert!(matched > 10.0 * unmatched, "{road}");
    let again = crate::live::Daemon::start(&config, &out, &[]);
    assert!(again.counter("snapshot_restored_samples") > 0);
    again.stop();
    assert!(analysis_of(&out) == before, "restored from the snapshot");
}
