//! End-to-end tests of `haulmon replay` on checked-in fixtures, against hand-computed expectations.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

use crate::common::{assert_ok, haulmon};

fn fixture(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
        .display()
        .to_string()
}

fn replay(inputs: &[String], extra: &[&str]) -> (tempfile::TempDir, Output) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out").display().to_string();
    let mut args: Vec<&str> = vec!["replay"];
    args.extend(inputs.iter().map(|s| s.as_str()));
    args.extend(["--out", &out]);
    args.extend(extra);
    let o = haulmon(&args);
    (dir, o)
}

fn alerts(dir: &Path) -> Vec<Value> {
    std::fs::read_to_string(dir.join("out/alerts.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn summary(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap()).unwrap()
}

fn of_kind<'a>(alerts: &'a [Value], kind: &str) -> Vec<&'a Value> {
    alerts.iter().filter(|a| a["kind"] == kind).collect()
}

/// tests/fixtures/torsion.csv: HT201 (793C), loaded at 250 t, 1 s apart, 06:00:00 local (MDT) = 12:00:00Z.
/// Baseline 8,000 kPa on every strut, so rack = pitch = roll = 0 except:
///   t=10..12 LF=RR=12,500/12,800/12,500  -> rack 9,000 / 9,600 / 9,000
///   t=20..21 LF=LR=12,600                -> roll 9,200
///   t=30     LF=20,000 RR=16,000 (1 sample: rack 20,000, must not alert)
///   t=40..42 LR=RR=12,500                -> pitch -9,000
#[test]
fn torsion_events_match_hand_computed_values() {
    let (dir, o) = replay(&[fixture("torsion.csv")], &[]);
    assert_ok(&o);
    let a = alerts(dir.path());

    let rack = of_kind(&a, "rack");
    assert_eq!(rack.len(), 1, "{rack:?}");
    let r = rack[0];
    assert_eq!(r["id"], "KUC-HT201-rack-1561982410000");
    assert_eq!(r["start"], "2019-07-01T12:00:10.000Z");
    assert_eq!(r["end"], "2019-07-01T12:00:12.000Z");
    assert_eq!(r["duration_s"], 2.0);
    assert_eq!(r["samples"], 3);
    assert_eq!(r["peak"], 9600.0);
    assert_eq!(r["peak_time"], "2019-07-01T12:00:11.000Z");
    assert_eq!(r["threshold"], 8500.0);
    assert_eq!(r["severity"], "warning");
    assert_eq!(r["load_state"], "loaded");
    assert_eq!(r["payload_t"], 250.0);
    assert_eq!(r["position"]["x_m"], 1110.0);

    let roll = of_kind(&a, "roll");
    assert_eq!(roll.len(), 1);
    assert_eq!(roll[0]["peak"], 9200.0);
    assert_eq!(roll[0]["samples"], 2);

    let pitch = of_kind(&a, "pitch");
    assert_eq!(pitch.len(), 1);
    assert_eq!(pitch[0]["peak"], -9000.0);
    assert_eq!(pitch[0]["start"], "2019-07-01T12:00:40.000Z");

    // One loaded cycle at 250 t against the 793C's 218 t rated: 114.68 %, a 10/10/20 warning.
    let over = of_kind(&a, "overload");
    assert_eq!(over.len(), 1);
    assert_eq!(over[0]["severity"], "warning");
    assert_eq!(over[0]["payload_ratio"], 1.1468);

    let s = summary(dir.path());
    let t = &s["trucks"][0];
    assert_eq!(t["truck"], "HT201");
    assert_eq!(t["samples"], 60);
    assert_eq!(t["torsion"]["rack"]["max_abs_kpa"], 20000.0);
    assert_eq!(t["torsion"]["rack"]["events"], 1);
    // Rack above the limit at t=10, 11, 12 and 30, each counted until the next sample 1 s later.
    assert_eq!(t["torsion"]["rack"]["time_above_s"], 4.0);
    // DFC = pressure x area / max static tire load. Largest: LF 20,000 kPa x 0.126 m^2 / 667.8 kN.
    let max_dfc = t["dfc"]["loaded"]["max"].as_f64().unwrap();
    assert!(
        (max_dfc - 20000.0 * 0.126 / 667.8).abs() < 1e-5,
        "{max_dfc}"
    );
    let max_force = t["dfc"]["max_strut_force_kn"].as_f64().unwrap();
    assert!((max_force - 2520.0).abs() < 1e-3, "{max_force}");
    // Empty samples: front 2,500 kPa x 0.126 / 667.8 and rear 2,400 x 0.114 / 667.8; the max is the front.
    let empty_max = t["dfc"]["empty"]["max"].as_f64().unwrap();
    assert!(
        (empty_max - 2500.0 * 0.126 / 667.8).abs() < 1e-5,
        "{empty_max}"
    );
    assert_eq!(t["dfc"]["empty"]["count"], 40);
}

#[test]
fn bad_rows_are_rejected_with_file_line_and_reason_and_counts_reconcile() {
    let (dir, o) = replay(&[fixture("bad_rows.csv")], &[]);
    assert_ok(&o);
    let s = summary(dir.path());
    let rows = &s["rows"];
    assert_eq!(rows["read"], 16);
    assert_eq!(rows["accepted"], 3);
    assert_eq!(rows["rejected"], 13);
    assert_eq!(
        rows["read"].as_u64(),
        Some(rows["accepted"].as_u64().unwrap() + rows["rejected"].as_u64().unwrap())
    );
    let mut rdr = csv::Reader::from_path(dir.path().join("out/rejected.csv")).unwrap();
    let got: Vec<(u64, String)> = rdr
        .records()
        .map(|r| {
            let r = r.unwrap();
            assert!(r[0].ends_with("bad_rows.csv"));
            (r[1].parse().unwrap(), r[2].to_string())
        })
        .collect();
    let want: Vec<(u64, &str)> = vec![
        (3, "wrong_field_count"),
        (4, "empty_field"),
        (5, "not_a_number"),
        (6, "out_of_range"),
        (7, "out_of_range"),
        (8, "out_of_range"),
        (9, "unknown_equipment"),
        (10, "bad_timestamp"),
        (12, "time_backwards"),
        (13, "duplicate_row"),
        (14, "bad_payload_status"),
        (15, "site_mismatch"),
        (17, "truncated_last_line"),
    ];
    let got_ref: Vec<(u64, &str)> = got.iter().map(|(l, c)| (*l, c.as_str())).collect();
    assert_eq!(got_ref, want);
}

#[test]
fn a_file_that_is_not_csv_is_rejected_line_by_line_without_failing() {
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("photo.jpg");
    let mut bytes = vec![0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x10, b'J', b'F', b'I', b'F'];
    bytes.extend((0..2000u32).map(|i| (i * 7919 % 251) as u8));
    std::fs::write(&junk, &bytes).unwrap();
    let (out, o) = replay(&[junk.display().to_string(), fixture("torsion.csv")], &[]);
    assert_ok(&o);
    let s = summary(out.path());
    assert_eq!(s["rows"]["accepted"], 60);
    assert!(s["rows"]["rejected"].as_u64().unwrap() >= 1);
    assert_eq!(
        s["rows"]["rejected"].as_u64(),
        s["rows"]["rejected_by_reason"]["not_a_log"].as_u64()
    );
    assert_eq!(s["unusable_files"][0]["file"], junk.display().to_string());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a usable log"));
}

#[test]
fn fatal_errors_exit_non_zero_with_a_one_line_cause() {
    let (_d, o) = replay(&["/nonexistent/day1.csv".to_string()], &[]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("/nonexistent/day1.csv"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");

    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[thresholds]\ntorsion_kpa = -1.0\n").unwrap();
    let cfg_s = cfg.display().to_string();
    let (_d, o) = replay(&[fixture("torsion.csv")], &["--config", &cfg_s]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("thresholds.torsion_kpa") && err.contains("bad.toml"),
        "{err}"
    );
}

#[test]
fn two_runs_give_byte_identical_alerts() {
    let (a, o1) = replay(&[fixture("torsion.csv"), fixture("bad_rows.csv")], &[]);
    let (b, o2) = replay(&[fixture("torsion.csv"), fixture("bad_rows.csv")], &[]);
    assert_ok(&o1);
    assert_ok(&o2);
    let x = std::fs::read(a.path().join("out/alerts.jsonl")).unwrap();
    let y = std::fs::read(b.path().join("out/alerts.jsonl")).unwrap();
    assert!(!x.is_empty());
    assert_eq!(x, y);
}

/// A truck's day split into two files and given in reverse order replays as the whole day does.
#[test]
fn files_are_merged_in_time_order() {
    let text = std::fs::read_to_string(fixture("torsion.csv")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let dir = tempfile::tempdir().unwrap();
    let (first, second) = (dir.path().join("a.csv"), dir.path().join("b.csv"));
    std::fs::write(
        &first,
        format!("{}\n{}\n", lines[0], lines[1..26].join("\n")),
    )
    .unwrap();
    std::fs::write(
        &second,
        format!("{}\n{}\n", lines[0], lines[26..].join("\n")),
    )
    .unwrap();
    let (split, o) = replay(
        &[second.display().to_string(), first.display().to_string()],
        &[],
    );
    assert_ok(&o);
    let (whole, o) = replay(&[fixture("torsion.csv")], &[]);
    assert_ok(&o);
    assert_eq!(summary(split.path())["rows"]["rejected"], 0);
    assert_eq!(alerts(split.path()), alerts(whole.path()));
}

#[test]
fn psi_mph_and_short_tons_are_converted_at_the_boundary() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("us.csv");
    // 1,305 psi = 8,997.66 kPa; rack needs LF+RR-RF-LR >= 8,500 kPa.
    let mut s = String::from("site_code,local_time,equipment_id,service_hours,payload_status,ground_speed,gear,payload,lf_strut,rf_strut,lr_strut,rr_strut,x_m,y_m,z_m\n");
    for t in 0..5 {
        let (lf, rr) = if (1..=3).contains(&t) {
            (1812.5, 1812.5)
        } else {
            (1160.0, 1160.0)
        };
        s += &format!(
            "KUC,2019-07-01 06:00:0{t}.000,HT301,5000,Loaded,30,6,265,{lf},1160,1160,{rr},,,\n"
        );
    }
    std::fs::write(&log, s).unwrap();
    let cfg = dir.path().join("us.toml");
    std::fs::write(
        &cfg,
        "[log]\npressure_unit = \"psi\"\nspeed_unit = \"mph\"\npayload_unit = \"short_ton\"\n",
    )
    .unwrap();
    let (out, o) = replay(
        &[log.display().to_string()],
        &["--config", &cfg.display().to_string()],
    );
    assert_ok(&o);
    let a = alerts(out.path());
    let rack = of_kind(&a, "rack");
    assert_eq!(rack.len(), 1, "{a:?}");
    // rack = 2 x (1812.5 - 1160) psi = 1,305 psi = 8,997.66 kPa
    let peak = rack[0]["peak"].as_f64().unwrap();
    assert!((peak - 1305.0 * 6.894_757).abs() < 0.05, "{peak}");
    // 265 short tons = 240.4 t
    assert!((rack[0]["payload_t"].as_f64().unwrap() - 240.40).abs() < 0.01);
    assert!(rack[0]["position"].is_null());
}

#[test]
fn json_flag_prints_the_summary_on_stdout() {
    let (_d, o) = replay(&[fixture("torsion.csv")], &["--json"]);
    assert_ok(&o);
    let v: Value = serde_json::from_slice(&o.stdout).expect("stdout is JSON");
    assert_eq!(v["rows"]["accepted"], 60);
    // #18: the summary says which models produced it.
    let model = v["model_version"].as_str().unwrap();
    assert!(
        model.len() == 64 && model.bytes().all(|b| b.is_ascii_hexdigit()),
        "{model}"
    );
}

/// The recording opens with CRC validation in the reference `mcap` Python package, in both encodings; the
/// default protobuf one decodes with `mcap-protobuf-support` from its embedded schemas, its `foxglove.Log`
/// is the Foxglove SDK's, and every field of every message agrees with the JSON recording of the same run.
/// CI installs the packages (.ci/run) and sets HAULMON_REQUIRE_PY_MCAP=1 so a missing one fails instead of
/// skipping.
#[test]
fn recording_validates_in_the_python_mcap_package() {
    for (module, install) in [
        ("mcap.reader", "pip install mcap"),
        ("mcap_protobuf.decoder", "pip install mcap-protobuf-support"),
        (
            "foxglove_schemas_protobuf.Log_pb2",
            "pip install foxglove-schemas-protobuf",
        ),
    ] {
        if !crate::common::python_module(module, "HAULMON_REQUIRE_PY_MCAP", install) {
            return;
        }
    }
    let (dir, o) = replay(&[fixture("torsion.csv")], &[]);
    assert_ok(&o);
    let json_config = dir.path().join("json.toml");
    std::fs::write(&json_config, "[recording]\nencoding = \"json\"\n").unwrap();
    let json_out = dir.path().join("json-out");
    let o = haulmon(&[
        "replay",
        &fixture("torsion.csv"),
        "--config",
        &json_config.display().to_string(),
        "--out",
        &json_out.display().to_string(),
    ]);
    assert_ok(&o);
    let n_alerts = alerts(dir.path()).len().to_string();
    let rec: PathBuf = dir.path().join("out/recording.mcap");
    let json_rec = json_out.join("recording.mcap");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/check_mcap.py");
    for args in [vec![&rec, &json_rec], vec![&json_rec]] {
        let check = Command::new("python3")
            .arg(&script)
            .arg(args[0])
            .arg("60")
            .arg(&n_alerts)
            .args(&args[1..])
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&check.stdout);
        assert!(
            check.status.success(),
            "{said}{}",
            String::from_utf8_lossy(&check.stderr)
        );
        let encoding = if args.len() == 2 { "protobuf" } else { "json" };
        assert!(said.contains(encoding), "{said}");
        if args.len() == 2 {
            assert!(said.contains("every field of 60 samples"), "{said}");
        }
    }
}

#[test]
fn config_commands_print_and_check() {
    let o = haulmon(&["config", "print-default"]);
    assert_ok(&o);
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("c.toml");
    std::fs::write(&f, &o.stdout).unwrap();
    let o = haulmon(&["config", "check", &f.display().to_string()]);
    assert_ok(&o);
    std::fs::write(&f, "site_idd = \"X\"\n").unwrap();
    let o = haulmon(&["config", "check", &f.display().to_string()]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("site_idd"));
}

/// `HAULMON_LOG_FORMAT=json`: every stderr line is one JSON object, and the replay's lines carry the
/// command span. An unknown format is a one-line error.
#[test]
fn json_log_format_writes_one_object_per_line() {
    let dir = tempfile::tempdir().unwrap();
    let o = crate::common::command()
        .args(["replay", &fixture("torsion.csv"), "--json", "--out"])
        .arg(dir.path())
        .env("HAULMON_LOG", "info")
        .env("HAULMON_LOG_FORMAT", "json")
        .output()
        .unwrap();
    assert_ok(&o);
    let stderr = String::from_utf8_lossy(&o.stderr);
    let lines: Vec<Value> = stderr
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .collect();
    let finished = lines
        .iter()
        .find(|l| l["fields"]["message"] == "replay finished")
        .unwrap_or_else(|| panic!("no `replay finished` line in {stderr}"));
    assert_eq!(finished["level"], "INFO");
    assert!(finished["fields"]["accepted"].as_u64().unwrap() > 0);
    assert!(
        finished["spans"]
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s["name"] == "haulmon" && s["command"] == "replay"),
        "{finished}"
    );
    let o = crate::common::command()
        .args(["config", "print-default"])
        .env("HAULMON_LOG_FORMAT", "xml")
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("HAULMON_LOG_FORMAT"), "{err}");
}

/// One row stamped in the year 2150 (a broken clock, far ahead of its truck but within the plausible
/// years) is rejected as `time_jump`, one in 9999 and one in 0000 as out of range (`time`,
/// `validation.earliest_year`/`latest_year`), and the truck's later rows are accepted. At 8111aae the
/// 9999 row became the truck's time and every later row was `time_backwards`, and year 0000 was accepted.
#[test]
fn one_far_future_row_is_rejected_and_does_not_poison_its_truck() {
    let dir = tempfile::tempdir().unwrap();
    let src = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv"),
    )
    .unwrap();
    let mut lines: Vec<String> = src.lines().take(400).map(str::to_string).collect();
    for (line, time) in [
        (100, "2150-12-31 23:59:59.000"),
        (200, "9999-12-31 23:59:59.000"),
        (300, "0000-01-01 00:00:00.000"),
    ] {
        let mut fields: Vec<String> = lines[line].split(',').map(str::to_string).collect();
        fields[1] = time.into();
        lines[line] = fields.join(",");
    }
    let log = dir.path().join("HT101_broken_clock.csv");
    std::fs::write(&log, lines.join("\n") + "\n").unwrap();
    let (out, o) = replay(&[log.display().to_string()], &[]);
    assert_ok(&o);
    let rows = &summary(out.path())["rows"];
    assert_eq!(
        (rows["accepted"].as_u64(), rows["rejected"].as_u64()),
        (Some(396), Some(3)),
        "{rows}"
    );
    let rejected = std::fs::read_to_string(out.path().join("out/rejected.csv")).unwrap();
    assert!(rejected.contains(",101,time_jump,"), "{rejected}");
    assert!(
        rejected.contains(",201,out_of_range,\"`time` = 9999 "),
        "{rejected}"
    );
    assert!(
        rejected.contains(",301,out_of_range,\"`time` = 0 "),
        "{rejected}"
    );
}

/// #16, local time at the autumn fold: a log in the default zone (America/Denver) through the night the
/// clocks went back (2019-11-03, 02:00 MDT became 01:00 MST), a row every 4 s, so the hour from 01:00 to
/// 02:00 local comes twice. The rows' order resolves it: every row is accepted, in one UTC run without
/// a gap or a repeat. At 8111aae the second pass took the first one's times and its 900 rows were
/// rejected as `time_backwards`.
#[test]
fn the_repeated_hour_at_the_autumn_fold_loses_no_row() {
    let dir = tempfile::tempdir().unwrap();
    let src = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv"),
    )
    .unwrap();
    let mut local: Vec<u32> = (40 * 60..2 * 3600).step_by(4).collect();
    local.extend((3600..2 * 3600).step_by(4));
    local.extend((2 * 3600..2 * 3600 + 10 * 60).step_by(4));
    let mut lines = vec![src.lines().next().unwrap().to_string()];
    for (row, s) in src.lines().skip(1).zip(&local) {
        let mut fields: Vec<String> = row.split(',').map(str::to_string).collect();
        fields[1] = format!(
            "2019-11-03 {:02}:{:02}:{:02}.000",
            s / 3600,
            s / 60 % 60,
            s % 60
        );
        lines.push(fields.join(","));
    }
    assert_eq!(lines.len(), local.len() + 1, "the sample has enough rows");
    let log = dir.path().join("HT101_fall_back.csv");
    std::fs::write(&log, lines.join("\n") + "\n").unwrap();
    let (out, o) = replay(&[log.display().to_string()], &[]);
    assert_ok(&o);
    let rows = &summary(out.path())["rows"];
    assert_eq!(rows["rejected"], 0, "{rows}");
    assert_eq!(
        rows["accepted"].as_u64(),
        Some(local.len() as u64),
        "{rows}"
    );
}

/// #16 item 1: stdout that cannot be written. At 8111aae each of these panicked (exit 101): a full
/// disk behind `> /dev/full`, and a reader that went away (`| head -c 10`). Now a full stdout is one
/// line naming the cause, and a closed pipe ends quietly with 141, as a process that SIGPIPE ended.
#[test]
fn stdout_that_cannot_be_written_is_one_line_or_a_quiet_end_never_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out").display().to_string();
    let logs = crate::common::sample_logs(".csv");
    let mut replay_args: Vec<&str> = vec!["replay"];
    replay_args.extend(logs.iter().map(String::as_str));
    replay_args.extend(["--out", &out, "--json"]);
    let run = |args: &[&str], stdout: std::process::Stdio| {
        crate::common::command()
            .args(args)
            .stdout(stdout)
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    for args in [
        &replay_args[..],
        &["config", "print-default"],
        &["replay", "--help"],
    ] {
        let full = std::fs::File::create("/dev/full").unwrap();
        let o = run(args, full.into()).wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert_eq!(
            err.trim_end().lines().collect::<Vec<_>>(),
            ["haulmon: cannot write to standard output: No space left on device (os error 28)"],
            "{args:?}"
        );
    }
    // The reader closes its end before anything is written.
    let mut child = run(&replay_args, std::process::Stdio::piped());
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(141),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        o.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// #16 item 7, in part: the OS cause is named once (8111aae printed "No such file or directory (os
/// error 2): No such file or directory (os error 2)"), and an `--out` that names a file says so (it
/// said only "File exists").
#[test]
fn errors_name_the_file_and_the_cause_once() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.csv").display().to_string();
    let out = dir.path().join("out").display().to_string();
    let file = dir.path().join("a-file").display().to_string();
    std::fs::write(&file, "x").unwrap();
    let sample = crate::common::sample_logs(".csv");
    for (args, names, cause) in [
        (
            vec!["replay", &missing, "--out", &out],
            &missing,
            "(os error 2)",
        ),
        (vec!["config", "check", &missing], &missing, "(os error 2)"),
        (
            vec!["replay", &sample[0], "--out", &file],
            &file,
            "it is a file, and the output must go to a folder",
        ),
    ] {
        let o = haulmon(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(names.as_str()), "{err}");
        assert_eq!(err.matches(cause).count(), 1, "{err}");
    }
}

/// #16 item 7, the rest: a full disk under an output (the file made a link to /dev/full, which refuses
/// every write with ENOSPC). The error names the file and the OS cause once, and a summary.json is not
/// written when alerts.jsonl or rejected.csv could not be: the summary never claims alerts that are not
/// in alerts.jsonl. At 8111aae summary.json was written beside an empty alerts.jsonl, and a full
/// recording.mcap said only "I/O error from writing, or reading a compression stream".
#[test]
fn a_full_disk_names_the_file_and_its_cause_and_no_summary_claims_what_is_not_written() {
    let sample = crate::common::sample_logs(".csv");
    for file in ["alerts.jsonl", "rejected.csv", "recording.mcap"] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        std::fs::create_dir_all(&out).unwrap();
        std::os::unix::fs::symlink("/dev/full", out.join(file)).unwrap();
        // A row the checks reject, so rejected.csv has more than its header to write.
        let bad = dir.path().join("HT101_bad.csv");
        let text = std::fs::read_to_string(&sample[0]).unwrap();
        let header = text.lines().next().unwrap();
        std::fs::write(&bad, format!("{header}\nnot,a,row\n")).unwrap();
        let mut args = vec!["replay".to_string()];
        args.extend(sample.iter().cloned());
        args.push(bad.display().to_string());
        args.extend(["--out".to_string(), out.display().to_string()]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = haulmon(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{file}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains(file), "{err}");
        assert_eq!(err.matches("No space left on device").count(), 1, "{err}");
        if file != "recording.mcap" {
            assert!(
                !out.join("summary.json").exists(),
                "{file}: a summary was written"
            );
        }
    }
}

/// #16 item 7, in part: a row of delimiters only is `empty_field` (8111aae: `bad_timestamp`).
#[test]
fn an_all_empty_row_is_an_empty_field() {
    let dir = tempfile::tempdir().unwrap();
    let sample = crate::common::sample_logs(".csv");
    let text = std::fs::read_to_string(&sample[0]).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    let empty = ",".repeat(header.matches(',').count());
    let log = dir.path().join("log.csv");
    let body: Vec<&str> = lines.take(3).collect();
    std::fs::write(&log, format!("{header}\n{empty}\n{}\n", body.join("\n"))).unwrap();
    let (out, o) = replay(&[log.display().to_string()], &[]);
    assert_ok(&o);
    let rejected = std::fs::read_to_string(out.path().join("out/rejected.csv")).unwrap();
    let rows: Vec<&str> = rejected.lines().skip(1).collect();
    assert_eq!(rows.len(), 1, "{rejected}");
    assert!(
        rows[0].contains(",2,empty_field,`timestamp` is empty,"),
        "{rejected}"
    );
}

/// #16 item 2: logs read once, as streams. At 8111aae the merge probed each file and opened it again,
/// so `cat LOG | haulmon replay /dev/stdin` read 4,671 rows, all `not_a_log`, and `<(head -41 LOG)`
/// was "empty". Now stdin (`-`) and process substitution give what the file gives.
#[test]
fn stdin_and_pipes_give_what_the_file_gives() {
    let log = crate::common::sample_logs(".csv").remove(0);
    let run = |shell: &str| -> (tempfile::TempDir, Value) {
        let dir = tempfile::tempdir().unwrap();
        let o = Command::new("bash")
            .arg("-c")
            .arg(format!(
                "{shell} --out {} --json",
                dir.path().join("out").display()
            ))
            .env("HAULMON", env!("CARGO_BIN_EXE_haulmon"))
            .env("XDG_CACHE_HOME", crate::common::cache_home())
            .env("LOG", &log)
            .output()
            .unwrap();
        assert_ok(&o);
        let mut summary: Value = serde_json::from_slice(&o.stdout).unwrap();
        summary["inputs"] = Value::Null;
        (dir, summary)
    };
    let (file, by_path) = run(r#""$HAULMON" replay "$LOG""#);
    assert!(by_path["rows"]["accepted"].as_u64().unwrap() > 5_000);
    for shell in [
        r#"cat "$LOG" | "$HAULMON" replay -"#,
        r#"cat "$LOG" | "$HAULMON" replay /dev/stdin"#,
        r#""$HAULMON" replay <(cat "$LOG")"#,
    ] {
        let (piped, summary) = run(shell);
        assert_eq!(summary, by_path, "{shell}");
        let alerts =
            |d: &tempfile::TempDir| std::fs::read(d.path().join("out/alerts.jsonl")).unwrap();
        assert_eq!(alerts(&piped), alerts(&file), "{shell}");
    }
    let (_, head) = run(r#""$HAULMON" replay <(head -41 "$LOG")"#);
    assert_eq!(head["rows"]["accepted"], 40, "{head}");
}

/// #16, compressed and odd encodings. A gzipped log (`.csv.gz`, by its content, so also on stdin, and
/// with two members as `cat a.gz b.gz` makes) gives what the plain file gives. A UTF-16 file, with or
/// without its byte-order mark, is an unusable file whose reason names the encoding. A Latin-1 export
/// reads: its accented header names and equipment ids match the config's. At 8111aae a .csv.gz was one
/// `not_a_log` row per binary line, UTF-16 was "header has no column `local_time`", and a Latin-1 id
/// was an unknown equipment shown with replacement characters.
#[test]
fn compressed_logs_read_and_odd_encodings_read_or_say_which() {
    let log = crate::common::sample_logs(".csv").remove(0);
    let dir = tempfile::tempdir().unwrap();
    let run = |shell: &str, config: Option<&Path>| -> (Value, Vec<u8>) {
        let out = dir.path().join(format!(
            "out{}",
            std::fs::read_dir(dir.path()).unwrap().count()
        ));
        let config = config.map_or(String::new(), |c| format!(" --config {}", c.display()));
        let o = Command::new("bash")
            .arg("-c")
            .arg(format!("{shell} --out {}{config} --json", out.display()))
            .env("HAULMON", env!("CARGO_BIN_EXE_haulmon"))
            .env("XDG_CACHE_HOME", crate::common::cache_home())
            .env("LOG", &log)
            .env("D", dir.path())
            .output()
            .unwrap();
        assert_ok(&o);
        let mut summary: Value = serde_json::from_slice(&o.stdout).unwrap();
        summary["inputs"] = Value::Null;
        (summary, std::fs::read(out.join("alerts.jsonl")).unwrap())
    };
    let plain = run(r#""$HAULMON" replay "$LOG""#, None);
    assert!(plain.0["rows"]["accepted"].as_u64().unwrap() > 5_000);
    for shell in [
        r#"gzip -c "$LOG" > "$D/log.csv.gz" && "$HAULMON" replay "$D/log.csv.gz""#,
        r#"gzip -c "$LOG" | "$HAULMON" replay -"#,
        r#"(head -2000 "$LOG" | gzip -c; tail -n +2001 "$LOG" | gzip -c) > "$D/two.csv.gz" && "$HAULMON" replay "$D/two.csv.gz""#,
    ] {
        assert_eq!(run(shell, None), plain, "{shell}");
    }
    for (to, why) in [
        ("UTF-16", "little-endian, with a byte-order mark"),
        ("UTF-16LE", "NUL bytes between the letters"),
    ] {
        let (summary, _) = run(
            &format!(
                r#"iconv -f UTF-8 -t {to} "$LOG" > "$D/{to}.csv" && "$HAULMON" replay "$D/{to}.csv""#
            ),
            None,
        );
        let reason = summary["unusable_files"][0]["reason"]
            .as_str()
            .unwrap_or_default();
        assert!(
            reason.contains("UTF-16") && reason.contains(why),
            "{summary}"
        );
        assert_eq!(summary["rows"]["accepted"], 0);
    }
    // Latin-1: the header's `equipment_id` renamed `equipo_nº` and the id HT101 renamed `CAMIÓN1`,
    // in ISO 8859-1 bytes; the config names both in UTF-8.
    let text = std::fs::read_to_string(&log).unwrap();
    let latin1: Vec<u8> = text
        .replacen("equipment_id", "equipo_nº", 1)
        .replace("HT101", "CAMIÓN1")
        .chars()
        .map(|c| u8::try_from(u32::from(c)).unwrap())
        .collect();
    std::fs::write(dir.path().join("latin1.csv"), latin1).unwrap();
    let config = dir.path().join("latin1.toml");
    std::fs::write(
        &config,
        "[log.columns]\nequipment = \"equipo_nº\"\n[fleet]\n\"CAMIÓN1\" = \"793B\"\n",
    )
    .unwrap();
    let (summary, _) = run(r#""$HAULMON" replay "$D/latin1.csv""#, Some(&config));
    assert_eq!(
        summary["rows"]["accepted"], plain.0["rows"]["accepted"],
        "{summary}"
    );
}

/// #20 item 4 ("loud when it cannot match"): the summary counts, per truck and for the fleet, the moving
/// samples matched to a road, those off every road and those without a position, with stationary
/// samples apart; a truck whose moving samples mostly match no road gets a warning naming the cause. At
/// 8111aae the HT101 log moved 25 km east and 7 km south gave 0 road segments without a word, and so did
/// the log with its positions removed.
#[test]
fn a_log_from_another_mine_or_without_positions_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let src = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data/HT101_2019-07-01.csv"),
    )
    .unwrap();
    let mut lines = src.lines();
    let header = lines.next().unwrap();
    let col = |name: &str| header.split(',').position(|c| c == name).unwrap();
    let (x, y, z) = (col("x_m"), col("y_m"), col("z_m"));
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    let write = |name: &str, edit: &dyn Fn(&mut Vec<String>)| {
        let mut text = format!("{header}\n");
        for r in &rows {
            let mut r = r.clone();
            edit(&mut r);
            text.push_str(&r.join(","));
            text.push('\n');
        }
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let shift = |v: &str, by: f64| format!("{:.1}", v.parse::<f64>().unwrap() + by);
    let as_is = write("HT101_here.csv", &|_| {});
    let moved = write("HT101_moved.csv", &|r| {
        r[x] = shift(&r[x], 25_000.0);
        r[y] = shift(&r[y], -7_000.0);
    });
    let blind = write("HT101_no_position.csv", &|r| {
        r[x].clear();
        r[y].clear();
        r[z].clear();
    });
    let road = |log: &str| -> (Value, String) {
        let (out, o) = replay(&[log.to_string()], &[]);
        assert_ok(&o);
        let s = summary(out.path());
        assert_eq!(
            s["trucks"][0]["road"], s["road"],
            "one truck: its counts are the fleet's"
        );
        (
            s["road"].clone(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (here, quiet) = road(&as_is);
    let moving = |r: &Value| {
        r["matched"].as_u64().unwrap()
            + r["unmatched"].as_u64().unwrap()
            + r["no_position"].as_u64().unwrap()
    };
    assert!(moving(&here) > 1_000, "{here}");
    assert!(here["unmatched_share"].as_f64().unwrap() < 0.2, "{here}");
    assert!(!quiet.contains("match no road"), "{quiet}");
    let (there, warned) = road(&moved);
    assert_eq!(there["matched"], 0, "{there}");
    assert_eq!(there["unmatched"].as_u64(), Some(moving(&here)), "{there}");
    assert_eq!(there["stationary"], here["stationary"]);
    assert_eq!(there["unmatched_share"], 1.0);
    assert!(
        warned.contains("HT101")
            && warned.contains("match no road")
            && warned.contains("another mine"),
        "{warned}"
    );
    let (none, warned) = road(&blind);
    assert_eq!(none["no_position"].as_u64(), Some(moving(&here)), "{none}");
    assert!(
        warned.contains("match no road") && warned.contains("no position"),
        "{warned}"
    );
}

/// #16 item 2: a folder argument stands for the .csv logs directly in it, sorted. At 8111aae `haulmon
/// replay FOLDER` failed on reading the folder as a file; a folder with no log is a clear error.
#[test]
fn a_folder_argument_is_its_csv_logs() {
    let logs = crate::common::sample_logs(".csv");
    let folder = tempfile::tempdir().unwrap();
    for log in &logs {
        let name = Path::new(log).file_name().unwrap();
        std::fs::copy(log, folder.path().join(name)).unwrap();
    }
    std::fs::write(folder.path().join("README.txt"), "not a log").unwrap();
    std::fs::create_dir(folder.path().join("old")).unwrap();
    std::fs::copy(&logs[0], folder.path().join("old/again.csv")).unwrap();
    let (by_files, o) = replay(&logs, &["--json"]);
    assert_ok(&o);
    let mut want: Value = serde_json::from_slice(&o.stdout).unwrap();
    let (by_folder, o) = replay(&[folder.path().display().to_string()], &["--json"]);
    assert_ok(&o);
    let mut got: Value = serde_json::from_slice(&o.stdout).unwrap();
    let inputs = got["inputs"].as_array().unwrap().clone();
    assert_eq!(inputs.len(), logs.len(), "{inputs:?}");
    assert!(inputs
        .iter()
        .all(|i| i.as_str().unwrap().ends_with(".csv") && !i.as_str().unwrap().contains("old")));
    want["inputs"] = Value::Null;
    got["inputs"] = Value::Null;
    assert_eq!(got, want);
    assert_eq!(alerts(by_folder.path()), alerts(by_files.path()));

    let empty = tempfile::tempdir().unwrap();
    let (_, o) = replay(&[empty.path().display().to_string()], &[]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&empty.path().display().to_string()) && err.contains("no .csv"),
        "{err}"
    );
}

/// #16 item 3: a row longer than `log.max_record_bytes` (64 KiB) is rejected as `record_too_long`
/// with its start kept, and the next line reads as ever; memory stays bounded on input without line
/// ends. At 8111aae `haulmon replay /dev/zero` passed 4 GB in 7 s, and a 200 MB line took 2.5 GB.
#[test]
fn an_overlong_row_is_rejected_and_memory_stays_bounded() {
    let dir = tempfile::tempdir().unwrap();
    let sample = crate::common::sample_logs(".csv").remove(0);
    let text = std::fs::read_to_string(&sample).unwrap();
    let lines: Vec<&str> = text.lines().take(101).collect();
    let plain = dir.path().join("plain.csv");
    std::fs::write(&plain, format!("{}\n", lines.join("\n"))).unwrap();
    let long = dir.path().join("long.csv");
    let huge = format!("{},{}", lines[50], "9".repeat(3 << 20));
    let mut with_long = lines.clone();
    with_long.insert(51, &huge);
    std::fs::write(&long, format!("{}\n", with_long.join("\n"))).unwrap();
    let (p, o) = replay(&[plain.display().to_string()], &["--json"]);
    assert_ok(&o);
    let want: Value = serde_json::from_slice(&o.stdout).unwrap();
    let (l, o) = replay(&[long.display().to_string()], &["--json"]);
    assert_ok(&o);
    let got: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(got["rows"]["accepted"], want["rows"]["accepted"]);
    assert_eq!(
        got["rows"]["rejected_by_reason"]["record_too_long"], 1,
        "{got}"
    );
    let rejected = std::fs::read_to_string(l.path().join("out/rejected.csv")).unwrap();
    let row = rejected.lines().nth(1).unwrap();
    assert!(row.contains(",52,record_too_long,"), "{}", &row[..200]);
    assert!(
        row.len() < 2_000,
        "only the start is kept: {} bytes",
        row.len()
    );
    assert_eq!(
        std::fs::read(l.path().join("out/alerts.jsonl")).unwrap(),
        std::fs::read(p.path().join("out/alerts.jsonl")).unwrap()
    );

    // Endless input without a line end: the peak memory after two seconds stays small.
    let mut child = crate::common::command()
        .args(["replay", "/dev/zero", "--out"])
        .arg(dir.path().join("zero"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(2));
    let status = std::fs::read_to_string(format!("/proc/{}/status", child.id())).unwrap();
    let _ = child.kill();
    let _ = child.wait();
    let peak_kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap();
    assert!(peak_kb < 100_000, "peak {peak_kb} kB on /dev/zero");
}

/// #16 item 6, in part: `config check` loads what replay and run would, so a `segments.site` that does
/// not exist fails the check (at 8111aae the check said ok and replay then failed on it). Relative paths
/// resolve against the working directory, as in replay.
#[test]
fn config_check_fails_on_a_missing_site_file() {
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("site.toml");
    std::fs::write(&config, "[segments]\nsite = \"no-such-site.toml\"\n").unwrap();
    let o = haulmon(&["config", "check", config.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("no-such-site.toml") && err.contains("segments.site"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    std::fs::write(&config, "[segments]\nsite = \"\"\n").unwrap();
    assert_ok(&haulmon(&["config", "check", config.to_str().unwrap()]));
}

/// #19, calibrations cached on disk. A replay with `calibration_cache.dir` writes one entry per distinct
/// calibration there; a second replay reads them (a warm cache) and writes byte for byte what the first
/// wrote and what a run without the cache writes; an entry made corrupt is reported by name, rebuilt and
/// replaced, and changes nothing in the outputs. At 72fc0fc every replay ran the multibody rides again.
#[test]
fn calibrations_are_cached_and_a_corrupt_entry_is_rebuilt() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cal");
    let with_cache = dir.path().join("cache.toml");
    // A surrogate load grid other than the built-in one: the built-in grid's tables for the built-in
    // section ship with haulmon and never enter the cache (checked at the end).
    let grid = "[segments]\nfe_surrogate_loads_kn = [500.0]\n";
    std::fs::write(
        &with_cache,
        format!(
            "{grid}[calibration_cache]\ndir = {:?}\n",
            cache.display().to_string()
        ),
    )
    .unwrap();
    let without = dir.path().join("off.toml");
    std::fs::write(
        &without,
        format!("{grid}[calibration_cache]\nenabled = false\n"),
    )
    .unwrap();
    let logs = crate::common::sample_logs(".csv");
    let run = |config: &Path, name: &str| -> (Vec<Vec<u8>>, String) {
        let out = dir.path().join(name);
        let mut args: Vec<&str> = vec!["replay"];
        args.extend(logs.iter().map(|s| s.as_str()));
        args.extend([
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let o = haulmon(&args);
        assert_ok(&o);
        let files = ["alerts.jsonl", "summary.json", "segments.json"]
            .map(|f| std::fs::read(out.join(f)).unwrap())
            .to_vec();
        (files, String::from_utf8_lossy(&o.stderr).into_owned())
    };
    let entries = || -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(&cache)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        v.sort();
        v
    };
    let (cold, _) = run(&with_cache, "cold");
    let made = entries();
    let kinds: Vec<String> = made
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for kind in ["roughness-", "unit-strains-", "fe-surrogate-"] {
        assert!(kinds.iter().any(|k| k.starts_with(kind)), "{kinds:?}");
    }
    assert!(kinds.iter().all(|k| k.ends_with(".bin")), "{kinds:?}");
    let stamp = |p: &Path| std::fs::metadata(p).unwrap().modified().unwrap();
    let stamps: Vec<_> = made.iter().map(|p| stamp(p)).collect();
    let (warm, _) = run(&with_cache, "warm");
    assert_eq!(warm, cold, "a warm cache writes what a cold one writes");
    assert_eq!(entries(), made);
    let after: Vec<_> = made.iter().map(|p| stamp(p)).collect();
    assert_eq!(
        after, stamps,
        "a warm run reads the entries, it does not rewrite them"
    );
    let (off, _) = run(&without, "off");
    assert_eq!(off, cold, "the cache changes nothing in the outputs");
    let roughness = made
        .iter()
        .find(|p| p.to_string_lossy().contains("roughness-"))
        .unwrap();
    let good = std::fs::read(roughness).unwrap();
    let mut bad = good.clone();
    bad[20] ^= 0x01;
    std::fs::write(roughness, &bad).unwrap();
    let (mended, stderr) = run(&with_cache, "mended");
    assert_eq!(mended, cold);
    assert!(
        stderr.contains("checksum") && stderr.contains(&roughness.display().to_string()),
        "{stderr}"
    );
    assert_eq!(
        std::fs::read(roughness).unwrap(),
        good,
        "rebuilt and replaced"
    );
    // The built-in grid: the shipped surrogate, no new cache entry.
    let builtin = dir.path().join("builtin.toml");
    let cache2 = dir.path().join("cal2");
    std::fs::write(
        &builtin,
        format!(
            "[calibration_cache]\ndir = {:?}\n",
            cache2.display().to_string()
        ),
    )
    .unwrap();
    run(&builtin, "builtin");
    let kinds: Vec<String> = std::fs::read_dir(&cache2)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        kinds.iter().any(|k| k.starts_with("roughness-")),
        "{kinds:?}"
    );
    assert!(
        !kinds.iter().any(|k| k.starts_with("fe-surrogate-")),
        "{kinds:?}"
    );
}

/// Whether the Python packages that read and decode a recording are there (CI: HAULMON_REQUIRE_PY_MCAP=1
/// makes a missing one fail instead of skipping).
fn python_mcap() -> bool {
    [
        ("mcap.reader", "pip install mcap"),
        ("mcap_protobuf.decoder", "pip install mcap-protobuf-support"),
        (
            "foxglove_schemas_protobuf.Log_pb2",
            "pip install foxglove-schemas-protobuf",
        ),
    ]
    .into_iter()
    .all(|(module, install)| {
        crate::common::python_module(module, "HAULMON_REQUIRE_PY_MCAP", install)
    })
}

/// `python3 tests/check_mcap.py ARGS...`, which must succeed; its stdout.
fn check_mcap(args: &[&Path]) -> String {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/check_mcap.py");
    let check = Command::new("python3")
        .arg(&script)
        .args(args)
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&check.stdout).into_owned();
    assert!(
        check.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&check.stderr)
    );
    said
}

/// `replay INPUTS --out OUT` with `recording.encoding` = `encoding`, which must succeed.
fn replay_encoded(inputs: &[String], dir: &Path, encoding: &str) -> PathBuf {
    let config = dir.join(format!("{encoding}.toml"));
    std::fs::write(&config, format!("[recording]\nencoding = \"{encoding}\"\n")).unwrap();
    let out = dir.join(encoding);
    let mut args: Vec<&str> = vec!["replay"];
    args.extend(inputs.iter().map(|s| s.as_str()));
    args.extend(["--config", config.to_str().unwrap()]);
    args.extend(["--out", out.to_str().unwrap()]);
    assert_ok(&haulmon(&args));
    out
}

/// Issue #35: the incidents are in the recording. Replaying the shipped sample in both encodings, the
/// `/incidents` messages are exactly the records of incidents.jsonl, one each, in its order, every field
/// the same (the JSON message is the line itself), each logged at its `at_ms`, with a `foxglove.Log` line
/// each on `/incidents/log` (protobuf), and the rest of the recording checks as before.
#[test]
fn the_recording_holds_every_incident_record_of_the_sample() {
    if !python_mcap() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let logs = crate::common::sample_logs(".csv");
    let protobuf = replay_encoded(&logs, dir.path(), "protobuf");
    let json = replay_encoded(&logs, dir.path(), "json");
    let incidents = protobuf.join("incidents.jsonl");
    let n = std::fs::read_to_string(&incidents).unwrap().lines().count();
    assert!(n > 0, "the sample has incident records");
    assert_eq!(
        std::fs::read(&incidents).unwrap(),
        std::fs::read(json.join("incidents.jsonl")).unwrap()
    );
    let samples = Path::new("32270");
    let alerts = std::fs::read_to_string(protobuf.join("alerts.jsonl"))
        .unwrap()
        .lines()
        .count()
        .to_string();
    let alerts = Path::new(&alerts);
    let flag = Path::new("--incidents");
    let (pb_rec, json_rec) = (protobuf.join("recording.mcap"), json.join("recording.mcap"));
    let said = check_mcap(&[&pb_rec, samples, alerts, &json_rec, flag, &incidents]);
    assert!(
        said.contains(&format!("{n} incident records, each the same")),
        "{said}"
    );
    let said = check_mcap(&[&json_rec, samples, alerts, flag, &incidents]);
    assert!(said.contains("json") && said.contains(&format!("{n} incident records")));
}

/// The same on synthetic logs with incidents of every cause (road, load, truck, sensor; six trucks for
/// two days, some 470 records): each record of incidents.jsonl is on `/incidents` once, in order, the
/// same, and none is missing, in both encodings.
#[test]
fn the_recording_holds_every_incident_record_of_synthetic_faults() {
    if !python_mcap() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let logs = dir.path().join("logs");
    let l = logs.to_str().unwrap();
    assert_ok(&haulmon(&[
        "synth",
        "--out",
        l,
        "--trucks",
        "6",
        "--days",
        "2",
        "--seed",
        "11",
        "--single-file",
    ]));
    for encoding in ["protobuf", "json"] {
        let out = replay_encoded(&[l.to_string()], dir.path(), encoding);
        let incidents = out.join("incidents.jsonl");
        let text = std::fs::read_to_string(&incidents).unwrap();
        let causes: std::collections::BTreeSet<String> = text
            .lines()
            .map(|l| serde_json::from_str::<Value>(l).unwrap()["cause"].to_string())
            .collect();
        assert_eq!(causes.len(), 4, "{causes:?}");
        let said = check_mcap(&[
            Path::new("--incidents-across"),
            &incidents,
            &out.join("recording.mcap"),
        ]);
        let v: Value = serde_json::from_str(said.trim()).unwrap();
        let n = text.lines().count();
        assert_eq!(v["lines"], n, "{said}");
        assert_eq!(v["recorded"], n, "{said}");
        assert_eq!(v["missing"], serde_json::json!([]), "{said}");
    }
}
