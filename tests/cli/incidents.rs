//! Incidents for people, end to end: `replay --orders DB` folds incidents.jsonl into the work-order
//! database, `haulmon incidents` lists, acknowledges, snoozes and shows them, `haulmon serve` gives them
//! on the API with the order actions' rules and streams each new record, and the daemon folds and
//! streams the records it writes (docs/FEED.md, "Incidents").

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::common::{haulmon, ok, replay_to, sample_logs};
use crate::serve::http;

const HT301: &str = "KUC-load-off_centre_load-HT301-1561983428184";
const HT201: &str = "KUC-load-overload-HT201-1561983953547";

fn incidents(db: &Path, args: &[&str]) -> std::process::Output {
    let mut all = vec!["incidents", "--db", db.to_str().unwrap()];
    all.extend(args);
    haulmon(&all)
}

/// `incidents list --json` (with `extra` flags): the ids listed, in order, and the items by id.
fn listed(db: &Path, extra: &[&str]) -> (Vec<String>, Vec<Value>) {
    let mut args = vec!["list", "--json"];
    args.extend(extra);
    let list: Value = serde_json::from_str(&ok(&incidents(db, &args))).unwrap();
    let items = list.as_array().unwrap().clone();
    (
        items
            .iter()
            .map(|i| i["id"].as_str().unwrap().to_string())
            .collect(),
        items,
    )
}

/// The lines of `incidents show` that are records (under `records:`, to the blank line).
fn record_lines(show: &str) -> usize {
    show.lines()
        .skip_while(|l| *l != "records:")
        .skip(1)
        .take_while(|l| !l.is_empty())
        .count()
}

/// The sample's replay with work orders open (a grading level that many segments reach), into `dir`,
/// with its two load incidents only: the road rule wants a third truck and the truck rule a bias beyond
/// the sample's planted warp (HT101, -2,507 kPa), so that the tests below follow those two. The
/// sample's road incident is checked in orders.rs, truck incidents in causes.rs.
fn replayed(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let config = dir.join("c.toml");
    std::fs::write(
        &config,
        "[segments]\ngrading_g_n0_m3 = 300e-6\n\
         [incidents]\nroad_min_trucks = 3\ntruck_bias_kpa = 4000.0\ntruck_release_kpa = 3000.0\n",
    )
    .unwrap();
    let (out, db) = (dir.join("out"), dir.join("orders.sqlite"));
    let text = replay_to(&sample_logs(".csv"), &config, &out, Some(&db));
    assert!(
        text.contains("new incident(s)"),
        "the replay says what it folded: {text}"
    );
    (config, out, db)
}

/// The sample's two load incidents (HT301 loaded off-centre, HT201 overloaded) reach the database with
/// `replay --orders`; an acknowledgement names who in `show`; a snooze hides one from `list` and
/// `--all` shows it; replaying again into the same database adds nothing and keeps what people did; the
/// CLI takes the work orders' rules for `--by` and `--at`, and a snooze's `--until`.
#[test]
fn replay_folds_the_incidents_and_the_cli_acts_on_them() {
    let dir = tempfile::tempdir().unwrap();
    let (config, out, db) = replayed(dir.path());
    let (ids, items) = listed(&db, &[]);
    assert_eq!(ids, [HT301, HT201], "critical first: {items:?}");
    let records = std::fs::read_to_string(out.join("incidents.jsonl")).unwrap();
    for i in &items {
        assert_eq!(i["cause"], "load");
        assert_eq!(i["state"], "open");
        assert_eq!(i["acknowledged_ms"], Value::Null);
        assert_eq!(i["work_order"], Value::Null);
        // The row is the incident's newest record.
        let newest = records
            .lines()
            .map(|l| serde_json::from_str::<Value>(l).unwrap())
            .filter(|r| r["id"] == i["id"])
            .max_by_key(|r| r["seq"].as_u64().unwrap())
            .unwrap();
        for k in ["seq", "severity", "reason", "alerts_total", "truck", "kind"] {
            assert_eq!(i[k], newest[k], "{k}");
        }
    }
    assert_eq!(items[0]["truck"], "HT301");
    assert_eq!(items[1]["kind"], "overload");
    let (by_cause, _) = listed(&db, &["--cause", "road"]);
    assert!(by_cause.is_empty());

    // Acknowledged, by whom: in the list and in `show`, with every record of its evidence.
    let o = incidents(&db, &["ack", HT201, "--by", "Ana Pérez"]);
    assert!(ok(&o).contains(HT201));
    let show = ok(&incidents(&db, &["show", HT201]));
    assert!(
        show.contains("acknowledged") && show.contains("by Ana Pérez"),
        "{show}"
    );
    let n_records = records.lines().filter(|l| l.contains(HT201)).count();
    assert_eq!(record_lines(&show), n_records, "{show}");
    assert!(show.contains("ack     by Ana Pérez"), "{show}");
    // Twice is refused, naming who did it first.
    let again = incidents(&db, &["ack", HT201, "--by", "Ben"]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("by Ana Pérez"));

    // Snoozed: out of the default list, in --all, for 8 hours.
    let o = incidents(&db, &["snooze", HT301, "--until", "8h", "--by", "Ben"]);
    assert!(ok(&o).contains("snoozed"));
    assert_eq!(listed(&db, &[]).0, [HT201]);
    let (all, items) = listed(&db, &["--all"]);
    assert_eq!(all, [HT301, HT201]);
    assert_eq!(items[0]["snoozed"], true);
    assert_eq!(items[0]["snoozed_by"], "Ben");
    let until = items[0]["snoozed_until_ms"].as_i64().unwrap();
    let now = jiff::Timestamp::now().as_millisecond();
    assert!((until - now - 8 * 3_600_000).abs() < 60_000, "{until}");
    let show = ok(&incidents(&db, &["show", HT301]));
    assert!(
        show.contains("snoozed until") && show.contains("snooze  by Ben until"),
        "{show}"
    );

    // Replayed again into the same database: nothing new, what people did kept.
    let before = listed(&db, &["--all"]).1;
    let text = replay_to(
        &sample_logs(".csv"),
        &config,
        &dir.path().join("again"),
        Some(&db),
    );
    assert!(
        text.contains("0 new record(s), 0 new incident(s)"),
        "{text}"
    );
    assert_eq!(listed(&db, &["--all"]).1, before);
    let show_again = ok(&incidents(&db, &["show", HT201]));
    assert_eq!(record_lines(&show_again), n_records, "{show_again}");
    assert_eq!(show_again.matches("ack     by").count(), 1, "{show_again}");

    // The order rules: names with control, invisible or direction characters, blank or too long;
    // times before the opening, past a day ahead, snoozes that end before they start or after 30 days.
    for (args, says) in [
        (vec!["ack", HT301, "--by", "a\nb"], "control"),
        (vec!["ack", HT301, "--by", "x\u{202E}y"], "invisible"),
        (vec!["ack", HT301, "--by", "  "], "1 to 64"),
        (
            vec!["ack", HT301, "--at", "2019-07-01T00:00:00Z"],
            "is before the incident",
        ),
        (
            vec!["ack", HT301, "--at", "9999-12-01T00:00:00Z"],
            "more than a day ahead",
        ),
        (vec!["snooze", HT301, "--until", "31d"], "--until"),
        (vec!["snooze", HT301, "--until", "745h"], "at most 30 days"),
        (
            vec!["snooze", HT301, "--until", "2019-07-01T00:00:00Z"],
            "must be after",
        ),
        (
            vec!["ack", "KUC-nothing", "--by", "Ana"],
            "no incident KUC-nothing",
        ),
    ] {
        let o = incidents(&db, &args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(says), "{args:?}: {err}");
    }
    assert_eq!(listed(&db, &["--all"]).1, before, "nothing recorded");
}

/// Kills the child when dropped, so a failing assertion leaves no server behind.
struct Killed(Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `haulmon serve` of `out` on `bind` (port 0); the process and the address to reach it on loopback.
fn serve(out: &Path, db: &Path, bind: &str, extra: &[&str]) -> (Killed, String) {
    let mut child = crate::common::command()
        .args(["serve", "--out", out.to_str().unwrap()])
        .args(["--orders", db.to_str().unwrap(), "--bind", bind])
        .args(extra)
        .stdout(Stdio::piped())
        .spawn()
        .expect("start haulmon serve");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let port = line
        .trim()
        .strip_suffix('/')
        .and_then(|a| a.rsplit(':').next())
        .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
        .to_string();
    (Killed(child), format!("127.0.0.1:{port}"))
}

fn get(addr: &str, path: &str) -> Value {
    let (status, body) = http(addr, "GET", path, &[], None);
    assert_eq!(status, 200, "{path}: {body}");
    serde_json::from_str(&body).unwrap()
}

fn ids(v: &Value) -> Vec<String> {
    v["incidents"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["id"].as_str().unwrap().to_string())
        .collect()
}

/// An event stream, read as it comes.
struct Events {
    s: TcpStream,
    seen: String,
}

impl Events {
    fn open(addr: &str) -> Events {
        let mut s = TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_millis(500)))
            .unwrap();
        s.write_all(format!("GET /api/events HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes())
            .unwrap();
        let mut e = Events {
            s,
            seen: String::new(),
        };
        e.wait_for("event: orders", Duration::from_secs(10));
        e
    }

    /// Read what comes within `d`.
    fn read_for(&mut self, d: Duration) {
        let deadline = Instant::now() + d;
        let mut buf = [0u8; 65536];
        while Instant::now() < deadline {
            match self.s.read(&mut buf) {
                Ok(0) => return,
                Ok(n) => self.seen.push_str(&String::from_utf8_lossy(&buf[..n])),
                Err(_) => {}
            }
        }
    }

    /// Read until what was read holds `what`, within `within`.
    fn wait_for(&mut self, what: &str, within: Duration) {
        let deadline = Instant::now() + within;
        let mut buf = [0u8; 65536];
        while !self.seen.contains(what) {
            assert!(
                Instant::now() < deadline,
                "no {what:?} in the stream: {}",
                self.seen
            );
            match self.s.read(&mut buf) {
                Ok(0) => panic!("the stream ended: {}", self.seen),
                Ok(n) => self.seen.push_str(&String::from_utf8_lossy(&buf[..n])),
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => panic!("{e}"),
            }
        }
    }
}

/// `haulmon serve` over a replay folder: the incidents on the API by cause, state and view, each with
/// its acknowledgement and snooze; the detail with every record and the actions; ack and snooze under
/// the order actions' rules (a hostile `by`, a bad time or `until`, an unknown field: 400, unknown 404,
/// twice 409, a form post from another origin refused); an `incident` event on the stream for a line
/// appended to incidents.jsonl, folded first, so that the new road incident is there with its
/// segment's work order; off loopback a token is needed for the actions.
#[test]
fn serve_gives_acts_on_and_streams_the_incidents() {
    let dir = tempfile::tempdir().unwrap();
    let (_config, out, db) = replayed(dir.path());
    let (_server, addr) = serve(&out, &db, "127.0.0.1:0", &[]);
    let all = get(&addr, "/api/incidents");
    assert_eq!(ids(&all), [HT301, HT201]);
    assert_eq!(all["matched"], 2);
    for (query, want) in [
        ("?cause=load", vec![HT301, HT201]),
        ("?cause=road", vec![]),
        ("?view=dispatcher", vec![HT301, HT201]),
        ("?view=grader", vec![]),
        ("?view=maintenance", vec![]),
        ("?state=closed", vec![]),
        ("?state=all&limit=1", vec![HT301]),
    ] {
        assert_eq!(
            ids(&get(&addr, &format!("/api/incidents{query}"))),
            want,
            "{query}"
        );
    }
    for bad in [
        "?cause=weather",
        "?state=gone",
        "?view=boss",
        "?limit=0",
        "?limit=1001",
        "?x=1",
    ] {
        assert_eq!(
            http(&addr, "GET", &format!("/api/incidents{bad}"), &[], None).0,
            400,
            "{bad}"
        );
    }
    let detail = get(&addr, &format!("/api/incidents/{HT201}"));
    let lines = std::fs::read_to_string(out.join("incidents.jsonl")).unwrap();
    let records: Vec<Value> = lines
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .filter(|r: &Value| r["id"] == HT201)
        .collect();
    assert_eq!(detail["records"].as_array().unwrap(), &records);
    assert_eq!(detail["actions"], json!([]));
    assert_eq!(
        http(&addr, "GET", "/api/incidents/KUC-none", &[], None).0,
        404
    );

    // The actions, under the order actions' rules.
    let ack = format!("/api/incidents/{HT201}/ack");
    let snooze = format!("/api/incidents/{HT301}/snooze");
    let now = jiff::Timestamp::now().as_millisecond();
    for bad in [
        json!({"by": "x\u{202E}y"}).to_string(),
        json!({"by": "a\u{1b}[2J"}).to_string(),
        json!({"by": "x".repeat(65)}).to_string(),
        json!({"by": 7}).to_string(),
        json!({"at_ms": "soon"}).to_string(),
        json!({"at_ms": 1_500_000_000_000i64}).to_string(),
        json!({"at_ms": 253_402_300_799_999i64}).to_string(),
        json!({"who": "Ana"}).to_string(),
        json!({"until_ms": now + 1000}).to_string(),
        "{\"by\": ".to_string(),
    ] {
        let (status, body) = http(&addr, "POST", &ack, &[], Some(&bad));
        assert_eq!(status, 400, "{bad}: {body}");
    }
    for bad in [
        String::new(),
        json!({"by": "Ben"}).to_string(),
        json!({"until_ms": now - 1}).to_string(),
        json!({"until_ms": now + 31 * 86_400_000}).to_string(),
        json!({"until_ms": now + 3_600_000, "by": "\u{200B}"}).to_string(),
    ] {
        let (status, body) = http(&addr, "POST", &snooze, &[], Some(&bad));
        assert_eq!(status, 400, "{bad}: {body}");
    }
    // A form post from another page is refused before anything is read.
    let (status, _) = http(
        &addr,
        "POST",
        &ack,
        &[("Origin", "http://evil.example")],
        Some("{}"),
    );
    assert_eq!(status, 403);
    assert_eq!(
        get(&addr, &format!("/api/incidents/{HT201}"))["actions"],
        json!([])
    );

    let (status, body) = http(&addr, "POST", &ack, &[], Some(r#"{"by": " Ana "}"#));
    assert_eq!(status, 200, "{body}");
    let acked: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(acked["acknowledged_by"], "Ana");
    assert!(acked["acknowledged_ms"].as_i64().unwrap() >= now);
    assert_eq!(http(&addr, "POST", &ack, &[], None).0, 409);
    assert_eq!(
        http(&addr, "POST", "/api/incidents/KUC-none/ack", &[], None).0,
        404
    );
    assert_eq!(
        http(
            &addr,
            "POST",
            &format!("/api/incidents/{HT201}/close"),
            &[],
            None
        )
        .0,
        404
    );
    let body = json!({"until_ms": now + 3_600_000, "by": "Ben"}).to_string();
    let (status, text) = http(&addr, "POST", &snooze, &[], Some(&body));
    assert_eq!(status, 200, "{text}");
    assert_eq!(ids(&get(&addr, "/api/incidents")), [HT201]);
    let with = get(&addr, "/api/incidents?snoozed=show");
    assert_eq!(ids(&with), [HT301, HT201]);
    assert_eq!(with["incidents"][0]["snoozed"], true);
    assert_eq!(with["incidents"][1]["acknowledged_by"], "Ana");
    let trail = &get(&addr, &format!("/api/incidents/{HT301}"))["actions"];
    assert_eq!(trail[0]["action"], "snooze");
    assert_eq!(trail[0]["by"], "Ben");
    assert_eq!(trail[0]["until_ms"], now + 3_600_000);

    // A road incident appended to incidents.jsonl (as a replay still running, or a daemon, writes it)
    // on a segment with an open work order: an `incident` event, and it is in the store by then,
    // linked to the order.
    let orders: Value =
        serde_json::from_str(&http(&addr, "GET", "/api/orders", &[], None).1).unwrap();
    let order = orders
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["state"] == "open")
        .expect("an open work order");
    let segment = order["segment"].as_u64().unwrap();
    let mut events = Events::open(&addr);
    let road_id = format!("KUC-road-rough_segment-seg{segment}-1561990000000");
    let mut road = records[0].clone();
    let o = road.as_object_mut().unwrap();
    for k in ["truck", "model"] {
        o.remove(k);
    }
    o.insert("id".into(), json!(road_id));
    o.insert("cause".into(), json!("road"));
    o.insert("kind".into(), json!("rough_segment"));
    o.insert("severity".into(), json!("warning"));
    o.insert("segment".into(), json!(segment));
    o.insert("route".into(), order["route"].clone());
    o.insert("index".into(), order["index"].clone());
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(out.join("incidents.jsonl"))
        .unwrap();
    // Half a line first: nothing is sent for it until it is whole.
    let text = road.to_string();
    let (head, tail) = text.split_at(40);
    f.write_all(head.as_bytes()).unwrap();
    f.flush().unwrap();
    std::thread::sleep(Duration::from_millis(1500));
    f.write_all(format!("{tail}\n").as_bytes()).unwrap();
    drop(f);
    events.wait_for(&road_id, Duration::from_secs(10));
    let event = events
        .seen
        .split("\n\n")
        .find(|e| e.contains(&road_id))
        .unwrap();
    assert!(event.contains("event: incident"), "{event}");
    assert_eq!(
        events.seen.matches("event: incident\n").count(),
        1,
        "nothing for the half line: {}",
        events.seen
    );
    let data = event
        .lines()
        .find_map(|l| l.strip_prefix("data: "))
        .unwrap();
    assert_eq!(serde_json::from_str::<Value>(data).unwrap(), road);
    let grader = get(&addr, "/api/incidents?view=grader");
    assert_eq!(ids(&grader), [road_id.as_str()]);
    assert_eq!(grader["incidents"][0]["work_order"], order["id"]);
    assert_eq!(
        get(&addr, &format!("/api/incidents/{road_id}"))["work_order"],
        order["id"]
    );
    // The CLI reads what `serve` folded.
    let (cli, _) = listed(&db, &["--cause", "road"]);
    assert_eq!(cli, [road_id.as_str()]);

    // Off loopback, with a token: the actions need it as the orders' do.
    let (_guarded, gaddr) = serve(&out, &db, "0.0.0.0:0", &["--token", "s3cret"]);
    let road_ack = format!("/api/incidents/{road_id}/ack");
    assert_eq!(http(&gaddr, "GET", "/api/incidents", &[], None).0, 401);
    assert_eq!(
        http(&gaddr, "POST", &road_ack, &[], Some(r#"{"by": "Cy"}"#)).0,
        401
    );
    assert_eq!(
        http(
            &gaddr,
            "POST",
            &road_ack,
            &[("Authorization", "Bearer wrong")],
            Some(r#"{"by": "Cy"}"#)
        )
        .0,
        401
    );
    let (status, body) = http(
        &gaddr,
        "POST",
        &road_ack,
        &[("Authorization", "Bearer s3cret")],
        Some(r#"{"by": "Cy"}"#),
    );
    assert_eq!(status, 200, "{body}");
    assert_eq!(
        serde_json::from_str::<Value>(&body).unwrap()["acknowledged_by"],
        "Cy"
    );
}

/// An acknowledgement or a snooze reaches the stream as one `incident_action` event with the incident
/// as it stands after it, whether the API or `haulmon incidents` took it (another process: the feed
/// sees its commit); a refused action sends none (before, no event came for either, #35's attack).
#[test]
fn actions_on_incidents_reach_the_stream_once() {
    let dir = tempfile::tempdir().unwrap();
    let (_config, out, db) = replayed(dir.path());
    let (_server, addr) = serve(&out, &db, "127.0.0.1:0", &[]);
    let mut events = Events::open(&addr);
    let (status, body) = http(
        &addr,
        "POST",
        &format!("/api/incidents/{HT201}/ack"),
        &[],
        Some(r#"{"by": "Ana"}"#),
    );
    assert_eq!(status, 200, "{body}");
    let ack_again = http(
        &addr,
        "POST",
        &format!("/api/incidents/{HT201}/ack"),
        &[],
        Some(r#"{"by": "Ana"}"#),
    );
    assert_eq!(ack_again.0, 409);
    ok(&incidents(
        &db,
        &["snooze", HT301, "--until", "8h", "--by", "Ben"],
    ));
    events.wait_for(&format!("\"id\":\"{HT301}\""), Duration::from_secs(10));
    // Time for the event's end, and for a duplicate to show if one were sent.
    events.read_for(Duration::from_millis(1500));
    let sent: Vec<Value> = events
        .seen
        .split("\n\n")
        .filter(|e| e.contains("event: incident_action\n"))
        .map(|e| {
            let data = e.lines().find_map(|l| l.strip_prefix("data: ")).unwrap();
            serde_json::from_str(data).unwrap()
        })
        .collect();
    assert_eq!(sent.len(), 2, "{}", events.seen);
    assert_eq!(sent[0]["id"], HT201);
    assert_eq!(sent[0]["action"]["action"], "ack");
    assert_eq!(sent[0]["action"]["by"], "Ana");
    assert_eq!(sent[0]["incident"]["acknowledged_by"], "Ana");
    assert_eq!(sent[1]["id"], HT301);
    assert_eq!(sent[1]["action"]["action"], "snooze");
    assert_eq!(sent[1]["action"]["by"], "Ben");
    assert_eq!(sent[1]["incident"]["snoozed"], true);
    let until = sent[1]["action"]["until_ms"].as_i64().unwrap();
    assert_eq!(
        until - sent[1]["action"]["at_ms"].as_i64().unwrap(),
        8 * 3_600_000
    );
}

/// The file a daemon writes once its feed listens.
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

/// The daemon folds each incident record it writes into its database (the feed's default,
/// orders.sqlite in its folder) and streams it as an `incident` event: the sample published into it
/// gives the replay's incidents, every record of incidents.jsonl on the stream; and a start on a
/// database that lacks them (a new file) folds the log whole.
#[test]
fn the_daemon_folds_and_streams_its_incident_records() {
    let dir = tempfile::tempdir().unwrap();
    let config = crate::live::live_config(dir.path(), "incidents", "");
    let out = dir.path().join("live");
    let daemon = crate::live::Daemon::start(&config, &out, &[]);
    let mut events = Events::open(&feed_addr(&out));
    let publish = crate::common::command()
        .arg("publish")
        .args(sample_logs(".csv"))
        .args(["--rate", "max", "--wait-s", "30", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    let report: Value = serde_json::from_str(&ok(&publish)).unwrap();
    assert_eq!(
        report["samples_confirmed"], report["samples_sent"],
        "{report}"
    );
    // Confirmed: the end of the stream, which closes the open events, was taken, and the records of
    // its batch written.
    let written: Vec<String> = std::fs::read_to_string(out.join("incidents.jsonl"))
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    assert!(written.len() >= 2, "{written:?}");
    events.wait_for(&written[written.len() - 1], Duration::from_secs(10));
    assert_eq!(
        events.seen.matches("event: incident\n").count(),
        written.len(),
        "one event per record written"
    );
    for line in &written {
        assert!(events.seen.contains(&format!("data: {line}\n")), "{line}");
    }
    daemon.stop();
    let db = out.join("orders.sqlite");
    // Every incident of the records written, the sample's two load incidents among them.
    let of_records = |lines: &[String]| -> std::collections::BTreeSet<String> {
        lines
            .iter()
            .map(|l| {
                serde_json::from_str::<Value>(l).unwrap()["id"]
                    .as_str()
                    .unwrap()
                    .to_string()
            })
            .collect()
    };
    let (ids, _) = listed(&db, &["--all"]);
    assert_eq!(
        ids.iter()
            .cloned()
            .collect::<std::collections::BTreeSet<_>>(),
        of_records(&written)
    );
    assert!(
        ids.contains(&HT301.to_string()) && ids.contains(&HT201.to_string()),
        "{ids:?}"
    );
    let replay_dir = dir.path().join("replay");
    crate::common::replay(
        &sample_logs(".csv"),
        &[
            "--config",
            config.to_str().unwrap(),
            "--out",
            replay_dir.to_str().unwrap(),
        ],
    );
    let replayed = std::fs::read_to_string(replay_dir.join("incidents.jsonl")).unwrap();
    assert_eq!(
        written.len(),
        replayed.lines().count(),
        "the daemon wrote the replay's records"
    );

    // A start on a database without them folds incidents.jsonl whole.
    for suffix in ["", "-wal", "-shm"] {
        let _ = std::fs::remove_file(format!("{}{suffix}", db.display()));
    }
    let daemon = crate::live::Daemon::start(&config, &out, &[]);
    feed_addr(&out);
    let (ids, items) = listed(&db, &["--all"]);
    assert_eq!(
        ids.iter()
            .cloned()
            .collect::<std::collections::BTreeSet<_>>(),
        of_records(&written)
    );
    let newest = written
        .iter()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|r| r["id"] == HT201)
        .map(|r| r["seq"].as_u64().unwrap())
        .max()
        .unwrap();
    let ht201 = items.iter().find(|i| i["id"] == HT201).unwrap();
    assert_eq!(ht201["seq"], newest);
    daemon.stop();
}

/// [`serve`] with its log (stderr, warnings and above) in `log`.
fn serve_logged(out: &Path, db: &Path, log: &Path) -> (Killed, String) {
    let mut child = crate::common::command()
        .args(["serve", "--out", out.to_str().unwrap()])
        .args(["--orders", db.to_str().unwrap(), "--bind", "127.0.0.1:0"])
        .env("HAULMON_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .expect("start haulmon serve");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .strip_prefix("listening on http://")
        .and_then(|a| a.strip_suffix('/'))
        .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
        .to_string();
    (Killed(child), addr)
}

/// Wait until `log` holds `what` (the server writes it as it goes), within 10 s.
fn log_says(log: &Path, what: &str) -> String {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let text = std::fs::read_to_string(log).unwrap_or_default();
        if text.contains(what) {
            return text;
        }
        assert!(Instant::now() < deadline, "no {what:?} in the log: {text}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A log line without the colours of the terminal format (`ESC [ … m`), so that what is left is what
/// the server wrote from the file.
fn without_colours(line: &str) -> String {
    let mut out = String::new();
    let mut rest = line;
    while let Some(i) = rest.find("\u{1b}[") {
        out.push_str(&rest[..i]);
        let after = &rest[i + 2..];
        match after.find('m') {
            Some(j) if after[..j].bytes().all(|b| b.is_ascii_digit() || b == b';') => {
                rest = &after[j + 1..]
            }
            _ => {
                out.push_str(&rest[i..i + 2]);
                rest = after;
            }
        }
    }
    out.push_str(rest);
    out
}

/// A record of the sample's, as another incident `id` with the changes `f` makes.
fn record_like(base: &Value, id: &str, f: impl Fn(&mut serde_json::Map<String, Value>)) -> String {
    let mut v = base.clone();
    let o = v.as_object_mut().unwrap();
    o.insert("id".into(), json!(id));
    f(o);
    v.to_string()
}

/// Lines of incidents.jsonl that are no record the store takes — an id with a bidi override (U+202E)
/// or an escape sequence, a 5 MB reason, a reason with control characters, no JSON — are refused the
/// same way whether they were in the log when `serve` started or appended after: each logged with its
/// file, line number and problem, none stored (404), none streamed; the genuine record after them is
/// stored and streamed. Found from outside: the refused lines were streamed as `incident` events, the
/// long and bidi ones stored and served, and those present at the start not logged at all.
#[test]
fn serve_refuses_bad_incident_lines_at_start_and_after() {
    let dir = tempfile::tempdir().unwrap();
    let (_config, out, db) = replayed(dir.path());
    let log_path = out.join("incidents.jsonl");
    let text = std::fs::read_to_string(&log_path).unwrap();
    let genuine = text.lines().count();
    let base: Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    let bidi = "KUC-load-overload-HT201\u{202E}-1561990000000";
    let escape = "KUC-load-overload-\u{1b}[2J-1561990000001";
    let long = "KUC-load-overload-HT201-1561990000002";
    let controls = "KUC-load-overload-HT201-1561990000003";
    let bad_lines = |tag: &str| {
        vec![
            record_like(&base, &format!("{bidi}{tag}"), |_| {}),
            record_like(&base, &format!("{escape}{tag}"), |_| {}),
            record_like(&base, &format!("{long}{tag}"), |o| {
                o.insert("reason".into(), json!("r".repeat(5 << 20)));
            }),
            record_like(&base, &format!("{controls}{tag}"), |o| {
                o.insert("reason".into(), json!("red\u{1b}[31m\r\nline"));
            }),
            "not json at all".to_string(),
        ]
    };
    // Present when `serve` starts: lines genuine+1 to genuine+5.
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(&log_path)
        .unwrap();
    for l in bad_lines("0") {
        writeln!(f, "{l}").unwrap();
    }
    drop(f);
    let stderr = dir.path().join("serve.log");
    let (_server, addr) = serve_logged(&out, &db, &stderr);
    let file = log_path.display().to_string();
    let logged = log_says(&stderr, &format!("{file}: line {}: ", genuine + 5));
    for (n, what) in [
        (1, "`id`"),
        (2, "`id`"),
        (3, "bytes, more than"),
        (4, "`reason`"),
        (5, "not an incident record"),
    ] {
        let at = format!("{file}: line {}: ", genuine + n);
        let line = logged
            .lines()
            .find(|l| l.contains(&at))
            .map(without_colours)
            .unwrap_or_else(|| panic!("no {at:?}: {logged}"));
        assert!(line.contains(what), "{line}");
        assert!(line.len() < 600, "{:.600}", line);
        assert!(
            !line.contains('\u{202E}') && !line.contains('\u{1b}'),
            "{line:?}"
        );
    }
    assert_eq!(ids(&get(&addr, "/api/incidents?state=all")), [HT301, HT201]);
    for id in [long, controls] {
        let (status, _) = http(&addr, "GET", &format!("/api/incidents/{id}0"), &[], None);
        assert_eq!(status, 404, "{id}");
    }

    // Appended while it runs: lines genuine+6 to genuine+10, then a genuine record.
    let mut events = Events::open(&addr);
    let good = "KUC-load-overload-HT201-1561990000009";
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(&log_path)
        .unwrap();
    let mut appended = bad_lines("1");
    appended.push(record_like(&base, good, |_| {}));
    f.write_all(format!("{}\n", appended.join("\n")).as_bytes())
        .unwrap();
    drop(f);
    events.wait_for(good, Duration::from_secs(10));
    assert_eq!(
        events.seen.matches("event: incident").count(),
        1,
        "only the genuine record is streamed: {:.2000}",
        events.seen
    );
    for id in [long, controls] {
        assert!(!events.seen.contains(id), "{id} streamed");
    }
    assert!(!events.seen.contains('\u{202E}') && !events.seen.contains("not json"));
    let logged = log_says(&stderr, &format!("{file}: line {}: ", genuine + 10));
    for n in 6..=10 {
        assert!(
            logged.contains(&format!("{file}: line {}: ", genuine + n)),
            "{logged}"
        );
    }
    assert!(
        !logged.contains(&format!("line {}: ", genuine + 11)),
        "{logged}"
    );
    let all = get(&addr, "/api/incidents?state=all");
    assert_eq!(all["matched"], 3, "{all}");
    assert_eq!(get(&addr, &format!("/api/incidents/{good}"))["id"], good);
}

/// A repeated query parameter is 400, not the last one winning (`?view=grader&view=maintenance` gave
/// the maintenance view past the grader's), on every route that takes parameters; a repeated `by` (or
/// any key) in an action's body is 400 and nothing is recorded; a body of `[]` says the body must be
/// a JSON object (it spoke of `at_ms`); a bad time parameter is said in the feed's words (jiff's named
/// its parser's internals); an unknown id with control and bidi characters comes back escaped and cut
/// short, as do unknown parameters and actions; the CLI's `--at` message keeps the milliseconds and its
/// parse errors are its own.
#[test]
fn repeated_parameters_and_keys_are_refused_and_messages_say_only_what_they_should() {
    let dir = tempfile::tempdir().unwrap();
    let (_config, out, db) = replayed(dir.path());
    let (_server, addr) = serve(&out, &db, "127.0.0.1:0", &[]);
    for path in [
        "/api/incidents?view=grader&view=maintenance",
        "/api/incidents?view=grader&view=grader",
        "/api/incidents?limit=1&cause=load&limit=2",
        "/api/incidents?state=all&token=a&token=b",
        "/api/alerts?truck=HT201&truck=HT301",
        "/api/alerts?since=0&since=1",
        "/api/fatigue?token=a&token=a",
    ] {
        let (status, body) = http(&addr, "GET", path, &[], None);
        assert_eq!(status, 400, "{path}: {body}");
        assert!(body.contains("given more than once"), "{path}: {body}");
    }
    assert_eq!(
        http(&addr, "GET", "/api/incidents?view=grader", &[], None).0,
        200
    );

    let ack = format!("/api/incidents/{HT201}/ack");
    for body in [
        r#"{"by": "Ana", "by": "Ben"}"#,
        r#"{"by": "Ana", "at_ms": 1561990000000, "by": "Ana"}"#,
        r#"{"at_ms": 1561990000000, "at_ms": 1561990000001}"#,
    ] {
        let (status, text) = http(&addr, "POST", &ack, &[], Some(body));
        assert_eq!(status, 400, "{body}: {text}");
        assert!(text.contains("given more than once"), "{text}");
    }
    let snooze = format!("/api/incidents/{HT201}/snooze");
    let now = jiff::Timestamp::now().as_millisecond();
    let twice = format!(
        r#"{{"until_ms": {}, "until_ms": {}}}"#,
        now + 1000,
        now + 2000
    );
    assert_eq!(http(&addr, "POST", &snooze, &[], Some(&twice)).0, 400);
    let (status, text) = http(
        &addr,
        "POST",
        "/api/orders/1/ack",
        &[],
        Some(r#"{"at_ms": 1561990000000, "by": "A", "by": "B"}"#),
    );
    assert_eq!(status, 400, "{text}");
    assert!(text.contains("given more than once"), "{text}");
    let detail = get(&addr, &format!("/api/incidents/{HT201}"));
    assert_eq!(detail["actions"], json!([]), "nothing recorded");

    for body in ["[]", "7", "\"ack\"", "null"] {
        let (status, text) = http(&addr, "POST", &ack, &[], Some(body));
        assert_eq!(status, 400, "{body}");
        let message = serde_json::from_str::<Value>(&text).unwrap()["error"]
            .as_str()
            .unwrap()
            .to_string();
        assert!(
            message.contains("must be a JSON object") && !message.contains("`at_ms` must"),
            "{body}: {message}"
        );
    }

    for path in [
        "/api/alerts?since=garbage",
        "/api/alerts?until=2019-13-45T00:00:00Z",
        // Offsets RFC 3339 has not (jiff's parser takes to ±25:59): a typing error, not a time.
        "/api/alerts?since=2019-07-01T12:00:00%2B25:00",
        "/api/alerts?since=2019-07-01T12:00:00%2B0800",
    ] {
        let (status, text) = http(&addr, "GET", path, &[], None);
        assert_eq!(status, 400, "{path}");
        assert!(text.contains("is not a time"), "{text}");
        assert!(!text.contains("parse"), "jiff's wording: {text}");
    }

    let hostile = format!("KUC-x%E2%80%AE%1B%5B2J{}", "y".repeat(300));
    for (method, path) in [
        ("GET", format!("/api/incidents/{hostile}")),
        ("POST", format!("/api/incidents/{hostile}/ack")),
    ] {
        let (status, text) = http(&addr, method, &path, &[], None);
        assert_eq!(status, 404, "{text}");
        let message = serde_json::from_str::<Value>(&text).unwrap()["error"]
            .as_str()
            .unwrap()
            .to_string();
        assert!(message.contains("\\u{202e}\\u{1b}[2J"), "{message}");
        assert!(!message.contains('\u{202E}') && !message.contains('\u{1b}'));
        assert!(message.len() < 120, "{message}");
    }
    for path in [
        "/api/incidents?%E2%80%AEx=1",
        "/api/alerts?%1B[2J=1",
        "/api/fatigue?%E2%80%AE=1",
    ] {
        let (status, text) = http(&addr, "GET", path, &[], None);
        assert_eq!(status, 400, "{path}");
        assert!(text.contains("unknown parameter") && !text.contains('\u{202E}'));
        assert!(!text.contains("\\u001b"), "the ESC raw in JSON: {text}");
    }
    let (status, text) = http(
        &addr,
        "POST",
        &format!("/api/incidents/{HT201}/%E2%80%AEack"),
        &[],
        None,
    );
    assert_eq!(status, 404);
    assert!(
        !text.contains('\u{202E}') && text.contains("\\u{202e}"),
        "{text}"
    );

    // The CLI: an action 84 ms before the opening (12:17:08.184) names both times to the ms; a bad
    // `--at` or `--until` is said in haulmon's words.
    let o = incidents(&db, &["ack", HT301, "--at", "2019-07-01T12:17:08.100Z"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("2019-07-01T12:17:08.100Z") && err.contains("2019-07-01T12:17:08.184Z"),
        "{err}"
    );
    for args in [
        vec!["ack", HT301, "--at", "yesterday"],
        vec!["snooze", HT301, "--until", "soon"],
        vec!["snooze", HT301, "--until", "8h", "--at", "2019-07-01 noon"],
        // Accepted before (jiff's parser): offsets past 23 hours, without the colon, with seconds.
        vec!["ack", HT301, "--at", "2019-07-01T20:00:00+25:00"],
        vec!["ack", HT301, "--at", "2019-07-01T20:00:00+0800"],
        vec!["snooze", HT301, "--until", "2019-07-02T06:00:00-24:30"],
        vec!["ack", HT301, "--at", "2019-07-01T20:00:00+08:00:00"],
    ] {
        let o = incidents(&db, &args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains("not a time"),
            "{args:?}: {err}"
        );
        assert!(!err.contains("parse"), "jiff's wording: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
    }
    let o = incidents(&db, &["show", "KUC-\u{1b}[2J\u{202E}"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("no incident"), "{err}");
    assert!(
        !err.contains('\u{1b}') && !err.contains('\u{202E}'),
        "{err:?}"
    );
}
