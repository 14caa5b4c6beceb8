//! Road learning on traces that are not the network test mine's dense 1 Hz ones (#38): a last window too
//! thin to judge the network by, and fixes every 30 s or every 90 s.

use std::path::Path;

use haulmon_core::site::Site;

use crate::common::{haulmon, ok};

/// A mine of one straight 1 km road between a loading area and a dump, six trucks for one day of six
/// hours (synth's fixes come about every 2 s, with 3 m of noise); the log files, sorted.
fn straight_road_logs(dir: &Path) -> Vec<String> {
    let mine = dir.join("straight.toml");
    std::fs::write(
        &mine,
        "segment_length_m = 50.0\nsection = \"seed\"\n\n[[routes]]\nname = \"straight\"\n\
         points = [[0.0, 0.0, 1300.0], [1000.0, 0.0, 1300.0]]\n",
    )
    .unwrap();
    let logs = dir.join("logs");
    ok(&haulmon(&[
        "synth",
        "--site",
        mine.to_str().unwrap(),
        "--trucks",
        "6",
        "--days",
        "1",
        "--hours",
        "6",
        "--out",
        logs.to_str().unwrap(),
    ]));
    let mut files: Vec<String> = std::fs::read_dir(&logs)
        .unwrap()
        .map(|e| e.unwrap().path().display().to_string())
        .filter(|p| p.ends_with(".csv"))
        .collect();
    files.sort();
    files
}

/// The log time of a row's `local_time` (the second field), ms; the zone is the same for every row.
fn row_ms(line: &str) -> i64 {
    let local = line.split(',').nth(1).unwrap();
    haulmon_core::time::parse_rfc3339_ms(&format!("{}Z", local.replace(' ', "T"))).unwrap()
}

/// The first and last log time of the files, ms.
fn span_ms(files: &[String]) -> (i64, i64) {
    let mut span = (i64::MAX, i64::MIN);
    for f in files {
        for line in std::fs::read_to_string(f).unwrap().lines().skip(1) {
            let t = row_ms(line);
            span = (span.0.min(t), span.1.max(t));
        }
    }
    span
}

/// The files with only each truck's rows at least `every_s` apart (its fixes every `every_s`).
fn thinned(files: &[String], every_s: i64, to: &Path) -> Vec<String> {
    std::fs::create_dir_all(to).unwrap();
    files
        .iter()
        .map(|f| {
            let text = std::fs::read_to_string(f).unwrap();
            let mut lines = text.lines();
            let mut out = format!("{}\n", lines.next().unwrap());
            let mut last = i64::MIN / 2;
            for line in lines {
                let t = row_ms(line);
                if t - last >= every_s * 1000 {
                    out += line;
                    out.push('\n');
                    last = t;
                }
            }
            let path = to.join(Path::new(f).file_name().unwrap());
            std::fs::write(&path, out).unwrap();
            path.display().to_string()
        })
        .collect()
}

/// `haulmon site learn FILES --out OUT`.
fn site_learn(files: &[String], out: &Path) -> std::process::Output {
    let mut args = vec!["site", "learn"];
    args.extend(files.iter().map(|s| s.as_str()));
    args.extend(["--out", out.to_str().unwrap()]);
    haulmon(&args)
}

fn read_site(path: &Path) -> Site {
    Site::parse(&std::fs::read_to_string(path).unwrap(), "learned").unwrap()
}

/// How far the active roads stray from the true centre line y = 0 between x = 50 and 950 m, and the
/// share of that stretch (every 10 m) within 15 m of one.
fn against_the_straight_road(site: &Site) -> (f64, f64) {
    let active: Vec<_> = site.roads.iter().filter(|r| !r.retired).collect();
    let worst = active
        .iter()
        .flat_map(|r| &r.points)
        .filter(|p| (50.0..=950.0).contains(&p[0]))
        .map(|p| p[1].abs())
        .fold(0.0, f64::max);
    let probes: Vec<f64> = (5..=95).map(|k| k as f64 * 10.0).collect();
    let covered = probes
        .iter()
        .filter(|&&x| {
            active.iter().any(|r| {
                r.points
                    .windows(2)
                    .any(|w| w[0][0].min(w[1][0]) <= x && x <= w[0][0].max(w[1][0]))
                    && r.points.iter().all(|p| p[1].abs() < 15.0)
            })
        })
        .count();
    (worst, covered as f64 / probes.len() as f64)
}

/// The 43 s case of #38: replay with `segments.site = "learn"` and windows that leave the logs' last
/// 43 s, or their last 3 minutes, alone in the last one. Before, the 3 minutes retired the road (coverage
/// 0: what they showed lay elsewhere), the learned file said "1 roads (1 retired)", its samples matched
/// no road, and nothing said why; the 43 s showed no road and kept it, with a warning that said no more.
#[test]
fn a_last_window_too_thin_to_judge_keeps_the_network_and_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let files = straight_road_logs(dir.path());
    let (first, last) = span_ms(&files);
    for tail_s in [43, 180] {
        let window_s = ((last - first) / 1000 - tail_s) as f64;
        let config = dir.path().join("learn.toml");
        std::fs::write(
            &config,
            format!(
                "[segments]\nsite = \"learn\"\n\n[roads]\nrelearn_days = {}\n",
                window_s / 86_400.0
            ),
        )
        .unwrap();
        let out = dir.path().join(format!("out{tail_s}"));
        let mut args = vec!["replay"];
        args.extend(files.iter().map(|s| s.as_str()));
        args.extend([
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let o = haulmon(&args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{stderr}");
        assert!(
            stderr.contains("too thin to judge") && stderr.contains("the one before it stays"),
            "last {tail_s} s: {stderr}"
        );
        let site = read_site(&out.join("site.learned.toml"));
        assert!(!site.roads.is_empty());
        assert!(
            site.roads.iter().all(|r| !r.retired),
            "last {tail_s} s: {:?}",
            site.roads
        );
        let text = std::fs::read_to_string(out.join("site.learned.toml")).unwrap();
        assert!(
            text.contains("too thin to judge") && text.contains("the network before it was kept"),
            "{text}"
        );
        let changes = std::fs::read_to_string(out.join("road_changes.jsonl")).unwrap();
        assert!(!changes.contains("retired"), "last {tail_s} s: {changes}");
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        let unmatched = summary["road"]["unmatched_share"].as_f64().unwrap();
        assert!(unmatched < 0.05, "last {tail_s} s: {unmatched}");
    }
}

/// Fixes every 30 s learned 0 roads with the default config, and said so with success (rc 0); fixes
/// every 90 s are sparser than the learner adapts to: refused, in one line naming the setting.
#[test]
fn fixes_every_30_s_learn_their_road_with_the_defaults_and_every_90_s_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let files = straight_road_logs(dir.path());
    let sparse = thinned(&files, 30, &dir.path().join("every30"));
    let out = dir.path().join("site30.toml");
    let said = ok(&site_learn(&sparse, &out));
    let site = read_site(&out);
    let (worst, covered) = against_the_straight_road(&site);
    assert!(covered >= 0.95, "{covered} of the road learned: {said}");
    assert!(worst < 8.0, "{worst:.1} m off the road: {said}");

    let sparser = thinned(&files, 90, &dir.path().join("every90"));
    let out = dir.path().join("site90.toml");
    let o = site_learn(&sparser, &out);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{stderr}");
    assert!(stderr.contains("roads.max_gap_s"), "{stderr}");
    assert!(!out.exists());
}
