//! Grading work orders end to end against the sample's ground truth: day 1 opens orders for rough
//! segments; the crew marks done the orders of segments the truth says were graded before day 2's shift
//! (at the true grading times), and a few orders of segments that were not graded at all (a false
//! "done"); replaying day 2 closes every truly graded one and reopens every false one, with the evidence,
//! in the same SQLite file across separate runs.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::common::{haulmon, ok, replay_to, sample_logs};

fn replay_into(files: &[String], config: &Path, out: PathBuf, db: &Path) -> String {
    replay_to(files, config, &out, Some(db))
}

#[test]
fn graded_orders_close_and_false_ones_reopen_against_ground_truth() {
    let dir = tempfile::tempdir().unwrap();
    // The sample's segments are class C (300-500e-6 m³): a lower grading threshold opens orders, and
    // half-hour windows let day 2's short shift verify gradings done before it.
    let config = dir.path().join("c.toml");
    std::fs::write(
        &config,
        "[segments]\ngrading_g_n0_m3 = 300e-6\nwindow_h = 0.5\nverify_passes = 5\nverify_fraction = 0.8\n",
    )
    .unwrap();
    let db = dir.path().join("orders.sqlite");
    let text = replay_into(
        &sample_logs("2019-07-01.csv"),
        &config,
        dir.path().join("o1"),
        &db,
    );
    assert!(text.contains("work orders"), "{text}");
    let list: Value = serde_json::from_str(&ok(&haulmon(&[
        "orders",
        "--db",
        db.to_str().unwrap(),
        "list",
        "--json",
    ])))
    .unwrap();
    let by_segment: BTreeMap<u64, i64> = list
        .as_array()
        .unwrap()
        .iter()
        .map(|o| (o["segment"].as_u64().unwrap(), o["id"].as_i64().unwrap()))
        .collect();
    assert!(by_segment.len() >= 10, "{} orders", by_segment.len());
    let tz = jiff::tz::TimeZone::get("America/Denver").unwrap();
    // The planted G(n0) of each segment per hour (local site time).
    let planted: BTreeMap<(String, u64), f64> = sample_truth("roughness.csv")
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                (f[0][..13].to_string(), f[1].parse().unwrap()),
                f[2].parse().unwrap(),
            )
        })
        .collect();
    // A grading is only distinguishable from estimate noise (±10-15 % per segment-day) where the road was
    // clearly rougher than a fresh grading (256e-6 m³) when the order opened: by the planted roughness
    // in that hour, not the estimate, which carries the estimator's bias (+10 % on the sample, -18 %
    // on the repeating road before #18).
    let clearly_rough: BTreeSet<i64> = list
        .as_array()
        .unwrap()
        .iter()
        .filter(|o| {
            let opened = jiff::Timestamp::from_millisecond(o["opened_ms"].as_i64().unwrap())
                .unwrap()
                .to_zoned(tz.clone());
            let hour = opened.strftime("%Y-%m-%d %H").to_string();
            let segment = o["segment"].as_u64().unwrap();
            planted.get(&(hour, segment)).is_some_and(|g| *g >= 350e-6)
        })
        .map(|o| o["id"].as_i64().unwrap())
        .collect();

    // Ground truth: gradings (local site time, America/Denver).
    let truth = sample_truth("gradings.csv");
    let gradings: Vec<(String, u64)> = truth
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].to_string(), f[1].parse().unwrap())
        })
        .collect();
    let to_utc = |local: &str| {
        let dt: jiff::civil::DateTime = local.replace(' ', "T").parse().unwrap();
        format!("{:.0}", dt.to_zoned(tz.clone()).unwrap().timestamp())
    };
    let db_s = db.to_str().unwrap();
    // `haulmon orders --db DB ACTION ID --at T`, which must succeed.
    let order = |action: &str, id: i64, at: &str| {
        ok(&haulmon(&[
            "orders",
            "--db",
            db_s,
            action,
            &id.to_string(),
            "--at",
            at,
        ]));
    };
    let mut graded = BTreeSet::new();
    for (t, seg) in &gradings {
        // Graded after day 1's shift and before day 2's (which starts 06:12).
        if t.as_str() > "2019-07-01 12:00" && t.as_str() < "2019-07-02 06:00" {
            if let Some(id) = by_segment.get(seg).filter(|id| clearly_rough.contains(id)) {
                order("ack", *id, &to_utc(t));
                order("done", *id, &to_utc(t));
                graded.insert(*id);
            }
        }
    }
    // A false "done": a segment not graded at all once day 1's shift began (06:04), when its order
    // could first open; one graded between the shifts (08:43-12:00) was graded after its order opened.
    let touched: BTreeSet<u64> = gradings
        .iter()
        .filter(|(t, _)| t.as_str() > "2019-07-01 06:00")
        .map(|(_, s)| *s)
        .collect();
    let fake: Vec<i64> = by_segment
        .iter()
        .filter(|(s, _)| !touched.contains(s))
        .map(|(_, id)| *id)
        .take(4)
        .collect();
    for id in &fake {
        order("done", *id, "2019-07-02T11:00:00Z");
    }
    assert!(
        graded.len() >= 3 && fake.len() == 4,
        "graded {graded:?}, fake {fake:?}"
    );
    // Marking a done order done again is refused, naming the state.
    let o = haulmon(&["orders", "--db", db_s, "done", &fake[0].to_string()]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("is done"));

    replay_into(
        &sample_logs("2019-07-02.csv"),
        &config,
        dir.path().join("o2"),
        &db,
    );
    let all: Value = serde_json::from_str(&ok(&haulmon(&[
        "orders", "--db", db_s, "list", "--all", "--json",
    ])))
    .unwrap();
    let state = |id: i64| {
        all.as_array()
            .unwrap()
            .iter()
            .find(|o| o["id"] == id)
            .map(|o| {
                (
                    o["state"].as_str().unwrap().to_string(),
                    o["reopen_count"].as_u64().unwrap(),
                    o["evidence"].as_str().unwrap_or("").to_string(),
                )
            })
            .unwrap()
    };
    for id in &graded {
        let (s, _, evidence) = state(*id);
        assert_eq!(s, "closed", "truly graded order {id}: {evidence}");
        assert!(evidence.contains("after grading"));
    }
    for id in &fake {
        let (s, reopened, evidence) = state(*id);
        assert_eq!(
            (s.as_str(), reopened),
            ("open", 1),
            "falsely done order {id}: {evidence}"
        );
    }
    let history = ok(&haulmon(&[
        "orders",
        "--db",
        db_s,
        "history",
        &fake[0].to_string(),
    ]));
    assert!(history.contains("reopened"), "{history}");
}

#[test]
fn missing_database_is_a_clear_error() {
    let o = haulmon(&["orders", "--db", "/nonexistent/orders.sqlite", "list"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("replay --orders creates it"));
}

/// `orders ack|done --by NAME --at T` take the feed's rules: a name with a control character (a line
/// break that would forge a line of `orders history`, a terminal escape) or over 64 characters is
/// refused, and so is a time before the order opened or a grading before its acknowledgement, naming
/// the order and both times; nothing is recorded. At 0bddbb9 all of these were recorded.
#[test]
fn crew_names_and_times_are_checked_on_the_cli() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("c.toml");
    std::fs::write(&config, "[segments]\ngrading_g_n0_m3 = 300e-6\n").unwrap();
    let db = dir.path().join("orders.sqlite");
    replay_into(
        &sample_logs("2019-07-01.csv"),
        &config,
        dir.path().join("o"),
        &db,
    );
    let db_s = db.to_str().unwrap();
    let list: Value =
        serde_json::from_str(&ok(&haulmon(&["orders", "--db", db_s, "list", "--json"]))).unwrap();
    let first = &list.as_array().unwrap()[0];
    let (id, opened) = (
        first["id"].as_i64().unwrap().to_string(),
        first["opened_ms"].as_i64().unwrap(),
    );
    let time = |ms: i64| jiff::Timestamp::from_millisecond(ms).unwrap().to_string();
    let refused = |args: &[&str], says: &[&str]| {
        let mut all = vec!["orders", "--db", db_s];
        all.extend(args);
        let o = haulmon(&all);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} succeeded");
        for s in says {
            assert!(err.contains(s), "{args:?}: {err}");
        }
    };
    let later = time(opened + 60_000);
    for by in [
        "Bob\n2019-07-01T13:00:00Z  closed        forged",
        "\u{1b}]0;pwned\u{7}",
        "Bob\r",
    ] {
        refused(
            &["ack", &id, "--at", &later, "--by", by],
            &["`by`", "control characters"],
        );
    }
    let long = "x".repeat(65);
    refused(
        &["done", &id, "--at", &later, "--by", &long],
        &["1 to 64 characters"],
    );
    let before = time(opened - 1000);
    for action in ["ack", "done"] {
        refused(
            &[action, &id, "--at", &before],
            &[&format!("work order {id}"), "before the order opened at"],
        );
    }
    // 1 ms early reads so: both times to the millisecond (they printed as the same second before).
    refused(
        &["ack", &id, "--at", &time(opened - 1)],
        &[
            &haulmon_core::time::format_utc_ms(opened - 1),
            &haulmon_core::time::format_utc_ms(opened),
        ],
    );
    // A time that is none is said in our words, what was given escaped (jiff's wording named its
    // parser's internals: "failed to parse year in date").
    let o = haulmon(&[
        "orders",
        "--db",
        db_s,
        "ack",
        &id,
        "--at",
        "2019-13-01\u{1b}[2J",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("not a time; give RFC 3339"),
        "{err}"
    );
    assert!(
        !err.contains("failed to parse") && !err.contains('\u{1b}'),
        "{err}"
    );
    // An offset RFC 3339 has not (hours 00 to 23) is no time, though jiff's parser takes it.
    let o = haulmon(&[
        "orders",
        "--db",
        db_s,
        "ack",
        &id,
        "--at",
        "2019-07-02T06:00:00+25:00",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("not a time; give RFC 3339"),
        "{err}"
    );
    let history = || ok(&haulmon(&["orders", "--db", db_s, "history", &id]));
    assert_eq!(
        history().lines().count(),
        1,
        "only the opening: {}",
        history()
    );
    ok(&haulmon(&[
        "orders", "--db", db_s, "ack", &id, "--at", &later, "--by", " Bob ",
    ]));
    refused(
        &["done", &id, "--at", &time(opened + 30_000)],
        &["before the order was acknowledged at"],
    );
    ok(&haulmon(&[
        "orders", "--db", db_s, "done", &id, "--at", &later,
    ]));
    let text = history();
    assert_eq!(text.lines().count(), 3, "{text}");
    assert!(text.lines().nth(1).unwrap().ends_with(" by Bob"), "{text}");
}

/// With the default config an order opens only where the roughness is established at the grading level
/// (`grading_g_n0_m3`, class E's lower limit): every order the sample opens is on a segment whose planted
/// G(n0) reached 0.8 x that level at some hour of the truth. Before the rule judged the lower confidence
/// bound over at least 20 passes, the sample opened an order on segment 5 (ore #5) at 12:05:09 UTC from
/// its first passes (priority 1.11), a class C segment whose planted G(n0) never exceeds 369e-6 m³
/// (a fifth of the level), and that ended the shift at priority 0.18.
#[test]
fn the_sample_opens_no_order_below_the_grading_level() {
    let dir = tempfile::tempdir().unwrap();
    let (out, all) = sample_orders(dir.path());
    let level = 2048e-6;
    let planted_max = planted_max();
    // The truth the case rests on: segment 5 stays class C, far below the level.
    assert!(planted_max[&5] < 370e-6, "{}", planted_max[&5]);
    for o in all.as_array().unwrap() {
        let segment = o["segment"].as_u64().unwrap();
        assert_ne!(segment, 5, "an order on segment 5: {o}");
        let planted = planted_max.get(&segment).copied().unwrap_or(0.0);
        assert!(
            planted >= 0.8 * level,
            "order {o} on a segment planted at most {planted:e} m³"
        );
    }
    // The segment report says why: segment 5's estimate over its last passes is well under the level.
    let segments: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("segments.json")).unwrap()).unwrap();
    let five = segments
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["segment"] == 5)
        .unwrap();
    let w = &five["work_order"];
    assert!(w["passes"].as_u64().unwrap() >= 20, "{w}");
    assert!(w["g_n0_upper_m3"].as_f64().unwrap() < level, "{w}");
    assert!(w["due_ms"].is_null(), "{w}");
}

/// The shipped sample plants segments above the grading level (replay-data/SCHEMA.md): with the default
/// config the replay opens a work order on each segment whose planted G(n0) reached the level
/// (`grading_g_n0_m3`) and on no other, and the trucks that share such a segment raise a road incident
/// there that names it. The segments come from the truth files. On main 0bddbb9 the sample planted no
/// segment above the level (class C at most): its one order was on a smooth road, and no road incident.
#[test]
fn the_sample_opens_a_work_order_and_a_road_incident_where_the_truth_is_rough() {
    let dir = tempfile::tempdir().unwrap();
    let (out, all) = sample_orders(dir.path());
    let level = 2048e-6;
    let planted_max = planted_max();
    let rough: BTreeSet<u64> = planted_max
        .iter()
        .filter(|(_, g)| **g >= level)
        .map(|(s, _)| *s)
        .collect();
    assert!(
        !rough.is_empty(),
        "the sample plants no segment above the level"
    );
    let ordered: BTreeSet<u64> = all
        .as_array()
        .unwrap()
        .iter()
        .map(|o| o["segment"].as_u64().unwrap())
        .collect();
    assert_eq!(ordered, rough, "orders {all}");
    // Road incidents: only on those segments, and on every one that two trucks of the truth drive
    // (truth/trucks.csv gives each truck's route, truth/segments.csv each segment's).
    let routes_of_trucks: Vec<String> = sample_truth("trucks.csv")
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap().to_string())
        .collect();
    let segments = sample_truth("segments.csv");
    let header: Vec<&str> = segments.lines().next().unwrap().split(',').collect();
    let (si, ri) = (
        header.iter().position(|h| *h == "segment").unwrap(),
        header.iter().position(|h| *h == "route").unwrap(),
    );
    let shared: BTreeSet<u64> = segments
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| routes_of_trucks.iter().filter(|r| **r == f[ri]).count() >= 2)
        .map(|f| f[si].parse().unwrap())
        .filter(|s| rough.contains(s))
        .collect();
    assert!(!shared.is_empty(), "no rough segment that two trucks drive");
    let incidents = std::fs::read_to_string(out.join("incidents.jsonl")).unwrap();
    let mut road: BTreeSet<u64> = BTreeSet::new();
    for l in incidents.lines() {
        let r: Value = serde_json::from_str(l).unwrap();
        if r["cause"] == "road" {
            let s = r["segment"].as_u64().unwrap();
            assert!(rough.contains(&s), "a road incident on segment {s}: {r}");
            road.insert(s);
        }
    }
    assert_eq!(road, shared, "road incidents");
}

/// The shipped sample replayed with the default config and `--orders` into `dir`: the output folder,
/// and every order (`orders list --all --json`).
fn sample_orders(dir: &Path) -> (PathBuf, Value) {
    let db = dir.join("orders.sqlite");
    let out = dir.join("o");
    crate::common::replay(
        &sample_logs(".csv"),
        &[
            "--out",
            out.to_str().unwrap(),
            "--orders",
            db.to_str().unwrap(),
        ],
    );
    let all = serde_json::from_str(&ok(&haulmon(&[
        "orders",
        "--db",
        db.to_str().unwrap(),
        "list",
        "--all",
        "--json",
    ])))
    .unwrap();
    (out, all)
}

/// A file of the sample's ground truth (replay-data/truth).
fn sample_truth(name: &str) -> String {
    std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("replay-data/truth")
            .join(name),
    )
    .unwrap()
}

/// The highest planted G(n0) of each segment of the sample (truth/roughness.csv), m³.
fn planted_max() -> BTreeMap<u64, f64> {
    let mut max: BTreeMap<u64, f64> = BTreeMap::new();
    for l in sample_truth("roughness.csv").lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        let m = max.entry(f[1].parse().unwrap()).or_insert(0.0);
        *m = m.max(f[2].parse().unwrap());
    }
    max
}
