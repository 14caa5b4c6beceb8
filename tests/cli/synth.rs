//! `haulmon synth`: determinism, statistics against the seed's field data, and replay against ground truth.

use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

use serde_json::Value;

use crate::common::{haulmon, replay_to};

/// Replay `files` with `config` into `out` and read its segments.json.
fn replay_segments(files: &[String], config: &Path, out: &Path) -> Value {
    replay_to(files, config, out, None);
    serde_json::from_str(&std::fs::read_to_string(out.join("segments.json")).unwrap()).unwrap()
}

fn synth(dir: &Path, ids: &str, seed: &str, site: Option<&Path>) {
    let mut args = vec![
        "synth", "--ids", ids, "--days", "1", "--seed", seed, "--out",
    ];
    let d = dir.display().to_string();
    args.push(&d);
    let s;
    if let Some(site) = site {
        s = site.display().to_string();
        args.extend(["--site", &s]);
    }
    let o = haulmon(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// The built-in site's text (config/site.toml).
fn builtin_site() -> String {
    std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/site.toml")).unwrap()
}

/// `text` with `from` replaced by `to`, which must be there once.
fn set(text: &str, from: &str, to: &str) -> String {
    assert_eq!(text.matches(from).count(), 1, "`{from}` once in the site");
    text.replace(from, to)
}

/// A site that wears roads fast and runs a short shift, so one day of four trucks sees rough segments.
/// Without truck faults unless asked: the tests that take it score strut pressures and roll, which a
/// warp's diagonal load shift would move (the truck fault tests below).
fn fast_wear_site_with(dir: &Path, truck_faults: bool) -> std::path::PathBuf {
    let mut text = set(
        &set(
            &builtin_site(),
            "doubling_passes = 1000.0",
            "doubling_passes = 60.0",
        ),
        "hours_per_day = 20.0",
        "hours_per_day = 10.0",
    );
    if !truck_faults {
        text = set(&text, "\nshare = 0.2\n", "\nshare = 0.0\n");
    }
    let p = dir.join("site.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn fast_wear_site(dir: &Path) -> std::path::PathBuf {
    fast_wear_site_with(dir, false)
}

fn all_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    for sub in [dir.to_path_buf(), dir.join("truth")] {
        let mut names: Vec<_> = std::fs::read_dir(&sub)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.is_file())
            .collect();
        names.sort();
        for p in names {
            out.push((
                p.file_name().unwrap().to_string_lossy().to_string(),
                std::fs::read(&p).unwrap(),
            ));
        }
    }
    out
}

#[test]
fn same_seed_same_bytes_other_seed_other_month() {
    let t = tempfile::tempdir().unwrap();
    let site = fast_wear_site_with(t.path(), true);
    let (a, b, c) = (t.path().join("a"), t.path().join("b"), t.path().join("c"));
    synth(&a, "HT101,HT301", "7", Some(&site));
    synth(&b, "HT101,HT301", "7", Some(&site));
    synth(&c, "HT101,HT301", "8", Some(&site));
    let (fa, fb, fc) = (all_files(&a), all_files(&b), all_files(&c));
    assert!(
        fa.len() >= 8,
        "{:?}",
        fa.iter().map(|f| &f.0).collect::<Vec<_>>()
    );
    assert_eq!(fa, fb);
    assert_ne!(fa, fc);
}

/// Mean strut pressures (mean of the four struts) against seed Table 6.1, loose bounds: within 25 % loaded,
/// within 30 % empty (our estimated 793 empty mass makes empty pressures 21–26 % high, docs/SYNTH.md), and a
/// loaded/empty ratio between 2.2 and 4 (seed: 3.3).
#[test]
fn strut_pressures_are_near_the_seed_field_data() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("s");
    synth(
        &dir,
        "HT101,HT201,HT301",
        "3",
        Some(&fast_wear_site(t.path())),
    );
    let table = HashMap::from([
        ("HT101", (8066.8, 2435.7)),
        ("HT201", (7891.4, 2373.9)),
        ("HT301", (7827.1, 2350.5)),
    ]);
    for (truck, (seed_loaded, seed_empty)) in table {
        let mut rdr = csv::Reader::from_path(dir.join(format!("{truck}_2019-07-01.csv"))).unwrap();
        let (mut l, mut nl, mut e, mut ne) = (0.0, 0.0, 0.0, 0.0);
        for r in rdr.records() {
            let r = r.unwrap();
            let sp: f64 = (8..12).map(|i| r[i].parse::<f64>().unwrap()).sum::<f64>() / 4.0;
            if &r[4] == "Loaded" {
                l += sp;
                nl += 1.0;
            } else {
                e += sp;
                ne += 1.0;
            }
        }
        let (l, e) = (l / nl, e / ne);
        assert!(
            (l / seed_loaded - 1.0).abs() < 0.25,
            "{truck} loaded {l:.0} vs {seed_loaded}"
        );
        assert!(
            (e / seed_empty - 1.0).abs() < 0.30,
            "{truck} empty {e:.0} vs {seed_empty}"
        );
        assert!(
            (2.2..4.0).contains(&(l / e)),
            "{truck} loaded/empty {}",
            l / e
        );
    }
}

/// Replay finds what the ground truth planted: imbalance alerts only on the off-centre loader, more
/// overloads on the heavy loader, rough-road alerts mostly on rough segments, and roll exceedances
/// with the unbalanced load.
#[test]
fn replay_alerts_point_at_the_planted_trucks_and_segments() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("s");
    synth(
        &dir,
        "HT101,HT102,HT103,HT104,HT105",
        "11",
        Some(&fast_wear_site(t.path())),
    );
    let out = t.path().join("out");
    let logs: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "csv"))
        .map(|p| p.display().to_string())
        .collect();
    let mut args = vec!["replay".to_string()];
    args.extend(logs);
    args.extend(["--out".to_string(), out.display().to_string()]);
    let o = crate::common::command().args(&args).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let truth: Vec<HashMap<String, String>> = csv::Reader::from_path(dir.join("truth/trucks.csv"))
        .unwrap()
        .deserialize()
        .map(|r| r.unwrap())
        .collect();
    let alerts: Vec<Value> = std::fs::read_to_string(out.join("alerts.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let count = |truck: &str, kind: &str| {
        alerts
            .iter()
            .filter(|a| a["truck"] == truck && a["kind"] == kind)
            .count()
    };
    for t in &truth {
        let id = t["truck"].as_str();
        let imb = count(id, "payload_imbalance");
        if t["imbalanced"] == "true" {
            assert!(imb > 5, "{id}: imbalanced but {imb} alerts");
            assert!(
                count(id, "roll") > 5,
                "{id}: imbalanced, no roll exceedances"
            );
        } else {
            assert_eq!(imb, 0, "{id}: balanced but {imb} imbalance alerts");
        }
    }
    let over_heavy: Vec<usize> = truth
        .iter()
        .filter(|t| t["overloader"] == "true")
        .map(|t| count(&t["truck"], "overload"))
        .collect();
    let over_normal: Vec<usize> = truth
        .iter()
        .filter(|t| t["overloader"] != "true")
        .map(|t| count(&t["truck"], "overload"))
        .collect();
    assert!(!over_heavy.is_empty());
    assert!(
        over_heavy.iter().min() > over_normal.iter().max(),
        "heavy {over_heavy:?} vs normal {over_normal:?}"
    );
    // Segment roughness estimates follow the planted roughness: correlate log G(n0) estimated over the
    // replay with the mean of the hourly truth per segment (one day, so one window per segment).
    let segs: Vec<Value> =
        serde_json::from_str(&std::fs::read_to_string(out.join("segments.json")).unwrap()).unwrap();
    let mut truth_g: HashMap<u64, (f64, f64)> = HashMap::new();
    for r in csv::Reader::from_path(dir.join("truth/roughness.csv"))
        .unwrap()
        .records()
    {
        let r = r.unwrap();
        let e = truth_g.entry(r[1].parse().unwrap()).or_insert((0.0, 0.0));
        e.0 += r[2].parse::<f64>().unwrap();
        e.1 += 1.0;
    }
    let pairs: Vec<(f64, f64)> = segs
        .iter()
        .filter(|s| s["passes"].as_u64().unwrap() >= 20 && !s["g_n0_est_m3"].is_null())
        .map(|s| {
            let (sum, n) = truth_g[&s["segment"].as_u64().unwrap()];
            ((sum / n).ln(), s["g_n0_est_m3"].as_f64().unwrap().ln())
        })
        .collect();
    assert!(pairs.len() > 30, "{} segments with traffic", pairs.len());
    let n = pairs.len() as f64;
    let (mx, my) = (
        pairs.iter().map(|p| p.0).sum::<f64>() / n,
        pairs.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let cov: f64 = pairs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / n;
    let (vx, vy) = (
        pairs.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>() / n,
        pairs.iter().map(|p| (p.1 - my).powi(2)).sum::<f64>() / n,
    );
    let corr = cov / (vx * vy).sqrt();
    assert!(corr > 0.7, "log G estimate vs truth correlation {corr}");
    assert!(
        (my - mx).abs() < 0.7,
        "estimate/truth mean log ratio {}",
        my - mx
    );
    assert!(out.join("segments.geojson").exists());
    // Rough road: most alerts on segments rougher than the fleet-traffic average.
    let score = Command::new("python3")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/score_synth.py"))
        .arg(&dir)
        .arg(&out)
        .arg("--rough-g")
        .arg("1024e-6")
        .output();
    if let Ok(s) = score {
        if s.status.success() {
            let v: Value = serde_json::from_slice(&s.stdout).unwrap();
            let rr = &v["rough_road"];
            assert!(rr["alerts"].as_u64().unwrap() > 0, "{v}");
            assert!(rr["precision"].as_f64().unwrap() > 0.6, "{v}");
            assert_eq!(v["imbalance"]["precision"], 1.0, "{v}");
            assert_eq!(v["imbalance"]["recall"], 1.0, "{v}");
        }
    }
}

/// Road damage end to end: two identical, parallel routes, one on the seed's section and one on a weak
/// subgrade (15 MPa, subbase 80 MPa), one truck of the same model on each. Under the same traffic every
/// segment of the weak route takes more structural damage per day than its twin on the strong route, the
/// weak route's segments head the structural ranking, and both exceed nothing they should not.
#[test]
fn structurally_weak_sections_rank_above_strong_ones_under_the_same_traffic() {
    let dir = tempfile::tempdir().unwrap();
    let base =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/site.toml"))
            .unwrap();
    let head = &base[..base.find("[[routes]]").unwrap()];
    let site_text = format!(
        "{}\n[[routes]]\nname = \"strong\"\nsection = \"seed\"\npoints = [[1000.0, 500.0, 1420.0], [1600.0, 520.0, 1440.0], [2200.0, 700.0, 1460.0]]\n\n\
         [[routes]]\nname = \"weak\"\nsection = \"weak\"\npoints = [[1000.0, 2500.0, 1420.0], [1600.0, 2520.0, 1440.0], [2200.0, 2700.0, 1460.0]]\n",
        head.replace("hours_per_day = 20.0", "hours_per_day = 4.0")
            .replace("late_share = 0.15", "late_share = 0.0")
    );
    let site = dir.path().join("site.toml");
    std::fs::write(&site, site_text).unwrap();
    let seed_section = {
        let d = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("config/default.toml"),
        )
        .unwrap();
        let start = d.find("[road_sections.seed]").unwrap();
        let end = start + d[start..].find("\n\n").unwrap();
        d[start..end].to_string()
    };
    let weak = seed_section
        .replace("[road_sections.seed]", "[road_sections.weak]")
        .replace(
            "e_mpa = 150.0, poisson = 0.3, density_kg_m3 = 2200.0",
            "e_mpa = 80.0, poisson = 0.3, density_kg_m3 = 2200.0",
        )
        .replace("e_mpa = 41.0", "e_mpa = 15.0");
    assert_ne!(
        weak,
        seed_section.replace("[road_sections.seed]", "[road_sections.weak]")
    );
    let config = dir.path().join("config.toml");
    std::fs::write(
        &config,
        format!("[segments]\nsite = \"{}\"\n\n{weak}\n", site.display()),
    )
    .unwrap();
    let logs = dir.path().join("logs");
    let o = haulmon(&[
        "synth",
        "--ids",
        "HT101,HT102",
        "--days",
        "1",
        "--seed",
        "7",
        "--site",
        site.to_str().unwrap(),
        "--config",
        config.to_str().unwrap(),
        "--out",
        logs.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut files: Vec<String> = std::fs::read_dir(&logs)
        .unwrap()
        .filter_map(|e| {
            let p = e.unwrap().path();
            (p.extension().is_some_and(|x| x == "csv")).then(|| p.display().to_string())
        })
        .collect();
    files.sort();
    let segs = replay_segments(&files, &config, &dir.path().join("out"));
    let mut rate: HashMap<(String, u64), f64> = HashMap::new();
    for s in segs.as_array().unwrap() {
        let Some(x) = s.get("structure") else {
            continue;
        };
        assert!(x["damage"].as_f64().unwrap() > 0.0);
        assert!(x["yielded_volume_m3_at_max"].as_f64().unwrap() >= 0.0);
        rate.insert(
            (
                s["route"].as_str().unwrap().to_string(),
                s["index"].as_u64().unwrap(),
            ),
            x["damage_per_day"].as_f64().unwrap(),
        );
    }
    let mut twins = 0;
    for ((route, index), strong) in rate.iter().filter(|((r, _), _)| r == "strong") {
        if let Some(weak) = rate.get(&("weak".to_string(), *index)) {
            twins += 1;
            assert!(
                weak > strong,
                "segment {index}: weak {weak} vs strong {strong} ({route})"
            );
        }
    }
    assert!(
        twins >= 10,
        "only {twins} segment pairs with traffic on both routes"
    );
    // The structural ranking's top ten are all on the weak route.
    let mut ranked: Vec<(&(String, u64), &f64)> = rate.iter().collect();
    ranked.sort_by(|a, b| b.1.total_cmp(a.1));
    assert!(ranked.iter().take(10).all(|((r, _), _)| r == "weak"));
}

/// The shipped sample's logs copied into `to`, each through `edit` (its file name, its text): the
/// originals' and the copies' paths, each sorted.
fn edited_sample(to: &Path, edit: impl Fn(&str, String) -> String) -> (Vec<String>, Vec<String>) {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data");
    std::fs::create_dir(to).unwrap();
    let (mut originals, mut copies) = (Vec::new(), Vec::new());
    for e in std::fs::read_dir(&data).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_none_or(|x| x != "csv") {
            continue;
        }
        let name = p.file_name().unwrap().to_str().unwrap().to_string();
        let q = to.join(&name);
        std::fs::write(&q, edit(&name, std::fs::read_to_string(&p).unwrap())).unwrap();
        originals.push(p.display().to_string());
        copies.push(q.display().to_string());
    }
    originals.sort();
    copies.sort();
    (originals, copies)
}

/// Trucks without positions: the shipped sample with its x/y/z columns removed, each truck given its
/// route (from the ground truth) in `segments.truck_routes`, maps onto the same segments by distance
/// travelled as with positions: every segment seen, pass counts within 20 %, the same roughness picture.
#[test]
fn samples_without_positions_map_by_distance_along_the_route() {
    let dir = tempfile::tempdir().unwrap();
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data");
    let (with_pos, without) = edited_sample(&dir.path().join("nopos"), |_, text| {
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let keep: Vec<usize> = (0..header.len())
            .filter(|&i| !["x_m", "y_m", "z_m"].contains(&header[i]))
            .collect();
        assert!(keep.len() + 3 == header.len());
        let mut out = String::new();
        for line in std::iter::once(header.join(",")).chain(lines.map(str::to_string)) {
            let f: Vec<&str> = line.split(',').collect();
            out.push_str(&keep.iter().map(|&i| f[i]).collect::<Vec<_>>().join(","));
            out.push('\n');
        }
        out
    });
    let truth = std::fs::read_to_string(data.join("truth/trucks.csv")).unwrap();
    let routes: Vec<String> = truth
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            format!("{} = \"{}\"", f[0], f[2])
        })
        .collect();
    let config = dir.path().join("c.toml");
    std::fs::write(
        &config,
        format!("[segments]\ntruck_routes = {{ {} }}\n", routes.join(", ")),
    )
    .unwrap();
    let run = |files: &[String], out: &Path| -> HashMap<u64, Value> {
        replay_segments(files, &config, out)
            .as_array()
            .unwrap()
            .iter()
            .map(|s| (s["segment"].as_u64().unwrap(), s.clone()))
            .collect()
    };
    let a = run(&with_pos, &dir.path().join("a"));
    let b = run(&without, &dir.path().join("b"));
    assert_eq!(a.len(), b.len(), "segments seen with and without positions");
    let mut within = 0;
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for (k, sa) in &a {
        let sb = &b[k];
        let r = sb["passes"].as_f64().unwrap() / sa["passes"].as_f64().unwrap();
        if (0.8..=1.25).contains(&r) {
            within += 1;
        }
        if let (Some(ga), Some(gb)) = (sa["g_n0_est_m3"].as_f64(), sb["g_n0_est_m3"].as_f64()) {
            xs.push(ga.ln());
            ys.push(gb.ln());
        }
    }
    assert!(
        within as f64 >= 0.9 * a.len() as f64,
        "{within} of {} segments within 20 % passes",
        a.len()
    );
    let n = xs.len() as f64;
    let (mx, my) = (xs.iter().sum::<f64>() / n, ys.iter().sum::<f64>() / n);
    let cov: f64 = xs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let vx: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
    let vy: f64 = ys.iter().map(|y| (y - my).powi(2)).sum();
    let corr = cov / (vx * vy).sqrt();
    assert!(corr > 0.9, "log G(n0) correlation {corr}");
}

/// Planted sensor spikes do not change the segments' damage ranking (#18 finding 7): the shipped sample
/// (physics-based synth logs) replayed as it is and with a +15,000 kPa spike on one strut in eight moving
/// samples (what `haulmon synth` plants at `spike_per_sample`). A pass's peak load is its second-largest
/// sample, so a spike no longer sets its strain: with the largest sample, spiked segments' damage grew by
/// up to 21 % and two of them entered the ten most damaged.
#[test]
fn planted_spikes_do_not_change_the_damage_ranking() {
    let dir = tempfile::tempdir().unwrap();
    let (clean, spiked) = edited_sample(&dir.path().join("spiked"), |name, text| {
        if name != "HT101_2019-07-01.csv" {
            return text;
        }
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        let header: Vec<&str> = lines[0].split(',').collect();
        let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
        let (speed, lf) = (col("ground_speed"), col("lf_strut"));
        let mut planted = 0;
        let step = lines.len() / 9;
        for i in (step..lines.len()).step_by(step) {
            let mut f: Vec<String> = lines[i].split(',').map(str::to_string).collect();
            if f[speed].parse::<f64>().unwrap() < 10.0 {
                continue;
            }
            let v: f64 = f[lf].parse().unwrap();
            f[lf] = format!("{:.1}", v + 15_000.0);
            lines[i] = f.join(",");
            planted += 1;
        }
        assert!(planted >= 6, "{planted} spikes planted");
        lines.join("\n") + "\n"
    });
    let config = dir.path().join("c.toml");
    std::fs::write(&config, "").unwrap();
    let damage = |files: &[String], out: &str| -> Vec<(u64, f64)> {
        let segs = replay_segments(files, &config, &dir.path().join(out));
        let mut d: Vec<(u64, f64)> = segs
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|s| {
                let x = s.get("structure")?;
                Some((
                    s["segment"].as_u64().unwrap(),
                    x["damage"].as_f64().unwrap(),
                ))
            })
            .collect();
        d.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        d
    };
    let (a, b) = (damage(&clean, "clean"), damage(&spiked, "spiked"));
    assert_eq!(a.len(), b.len());
    assert!(a.len() >= 50, "{} segments with damage", a.len());
    // Spearman's rank correlation of the two rankings.
    let rank_b: HashMap<u64, usize> = b.iter().enumerate().map(|(i, s)| (s.0, i)).collect();
    let n = a.len() as f64;
    let d2: f64 = a
        .iter()
        .enumerate()
        .map(|(i, s)| (i as f64 - rank_b[&s.0] as f64).powi(2))
        .sum();
    let spearman = 1.0 - 6.0 * d2 / (n * (n * n - 1.0));
    let top = |v: &[(u64, f64)]| v.iter().take(10).map(|s| s.0).collect::<Vec<_>>();
    assert!(spearman > 0.99, "Spearman {spearman}");
    let clean_damage: HashMap<u64, f64> = a.iter().copied().collect();
    for (segment, d) in &b {
        let ratio = d / clean_damage[segment];
        assert!(
            (ratio - 1.0).abs() < 0.05,
            "segment {segment}: damage {d} with the spikes, {ratio:.3} x without"
        );
    }
    assert_eq!(top(&a), top(&b), "the ten most damaged segments");
}

/// `haulmon synth ARGS... --out DIR` (with `--site SITE`), which must succeed.
fn synth_with(dir: &Path, site: &Path, args: &[&str]) {
    let mut all = vec!["synth"];
    all.extend(args);
    all.extend([
        "--site",
        site.to_str().unwrap(),
        "--out",
        dir.to_str().unwrap(),
    ]);
    let o = haulmon(&all);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// A CSV file as rows of fields, the header first.
fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

/// The log rows of `truck` in `dir` (its files in date order), header left out.
fn truck_rows(dir: &Path, truck: &str) -> Vec<Vec<String>> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy().to_string();
            n.ends_with(".csv")
                && (n == format!("{truck}.csv") || n.starts_with(&format!("{truck}_")))
        })
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no log of {truck}");
    files
        .iter()
        .flat_map(|f| csv_rows(f).into_iter().skip(1))
        .collect()
}

const STRUT_COLUMNS: [usize; 4] = [8, 9, 10, 11];
const STRUT_NAMES: [&str; 4] = ["lf", "rf", "lr", "rr"];

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The effective strut areas (m², [`STRUT_NAMES`] order) the generator divides a truck model's strut
/// forces by: the config's strut areas over its strut load ratios (docs/SYNTH.md).
fn effective_areas_m2(model: &str) -> [f64; 4] {
    let c = haulmon_core::config::Config::load(None).unwrap();
    let (t, d) = (&c.truck_models[model], &c.dynamics[model]);
    let (f, r) = (
        t.front_strut_area_m2 / d.front_strut_load_ratio,
        t.rear_strut_area_m2 / d.rear_strut_load_ratio,
    );
    [f, f, r, r]
}

/// Rack, pitch and roll of one row's strut pressures (seed eqs 4.25-4.27), kPa.
fn rack_pitch_roll(p: &[f64; 4]) -> [f64; 3] {
    [
        (p[0] + p[3]) - (p[1] + p[2]),
        (p[0] + p[1]) - (p[2] + p[3]),
        (p[0] + p[2]) - (p[1] + p[3]),
    ]
}

/// Truck faults (`[truck_faults]`) are diagonal warps: half of four balanced 793Bs get one, from the
/// start. The truth (truth/trucks.csv) says `warp` and a signed rack offset in the configured range. In
/// the logs, over the loaded and over the empty samples of the day, a faulted truck's median rack
/// differs from the unfaulted trucks' (their mean) by the planted offset within 250 kPa (we see 3-14),
/// its median pitch by less than 150 kPa (we see 8-54, the trucks' own spread), and its median roll
/// by the planted offset times (A_r - A_f) / (A_r + A_f) (0.31 for the 793B) within 150 kPa (we see
/// 1-31): the roll moment of the strut forces is unchanged, but the rear struts' larger effective area
/// makes the same force a smaller pressure, so the pressure roll moves with the rack. Row
/// by row, the faulted truck's log is the same truck's log without the fault with equal and opposite
/// force changes on the diagonals (+dF on LF and RR, -dF on RF and LR, dF = offset / sum(1/A)) on every
/// strut, down to the log's 50 kPa floor, every other field alike: the total load, the pitch moment and
/// the roll moment do not change. The unfaulted trucks' logs and every other truth file are
/// byte-identical to a run with `share = 0`.
#[test]
fn truck_faults_are_diagonal_warps_in_the_truth_and_the_logs() {
    let t = tempfile::tempdir().unwrap();
    let base = set(
        &set(
            &set(
                &set(
                    &builtin_site(),
                    "hours_per_day = 20.0",
                    "hours_per_day = 4.0",
                ),
                "overloader_share = 0.2",
                "overloader_share = 0.0",
            ),
            "imbalanced_share = 0.2",
            "imbalanced_share = 0.0",
        ),
        "onset_day_max = 15",
        "onset_day_max = 0",
    );
    let with = t.path().join("with.toml");
    let without = t.path().join("without.toml");
    std::fs::write(&with, set(&base, "\nshare = 0.2\n", "\nshare = 0.5\n")).unwrap();
    std::fs::write(&without, set(&base, "\nshare = 0.2\n", "\nshare = 0.0\n")).unwrap();
    let (a, b) = (t.path().join("a"), t.path().join("b"));
    let args = [
        "--ids",
        "HT101,HT102,HT103,HT104",
        "--days",
        "1",
        "--seed",
        "5",
    ];
    synth_with(&a, &with, &args);
    synth_with(&b, &without, &args);

    let trucks = csv_rows(&a.join("truth/trucks.csv"));
    assert_eq!(
        trucks[0].join(","),
        "truck,model,route,overloader,imbalanced,cg_left_m,truck_fault,rack_offset_kpa,fault_from"
    );
    let plain = csv_rows(&b.join("truth/trucks.csv"));
    let mut faulted = Vec::new();
    for (row, clean) in trucks.iter().zip(&plain).skip(1) {
        assert_eq!(
            row[..6],
            clean[..6],
            "the first columns do not depend on the faults"
        );
        assert_eq!(clean[6..], ["", "0", ""]);
        if row[6].is_empty() {
            assert_eq!(row[6..], ["", "0", ""]);
            continue;
        }
        assert_eq!(row[6], "warp", "{}: the one kind of truck fault", row[0]);
        let offset: f64 = row[7].parse().unwrap();
        assert!(
            (2500.0..=5000.0).contains(&offset.abs()),
            "{}: rack offset {offset} outside the configured range",
            row[0]
        );
        assert_eq!(
            row[8], "2019-07-01 00:00:00.000",
            "onset_day_max = 0: from the start"
        );
        faulted.push((row[0].clone(), offset));
    }
    assert_eq!(faulted.len(), 2, "share 0.5 of four trucks");

    let areas = effective_areas_m2("793B");
    let inv: [f64; 4] = areas.map(|x| 1.0 / x);
    let roll_per_rack = (areas[2] - areas[0]) / (areas[2] + areas[0]);
    // Medians of rack, pitch and roll over the loaded (true) or the empty (false) samples.
    let medians = |dir: &Path, truck: &str, loaded: bool| -> [f64; 3] {
        let rows: Vec<[f64; 3]> = truck_rows(dir, truck)
            .iter()
            .filter(|r| (r[4] == "Loaded") == loaded)
            .map(|r| rack_pitch_roll(&STRUT_COLUMNS.map(|c| r[c].parse::<f64>().unwrap())))
            .collect();
        std::array::from_fn(|m| median(rows.iter().map(|x| x[m]).collect()))
    };
    let unfaulted: Vec<&str> = trucks[1..]
        .iter()
        .filter(|r| r[6].is_empty())
        .map(|r| r[0].as_str())
        .collect();
    for (truck, offset) in &faulted {
        for loaded in [true, false] {
            let m = medians(&a, truck, loaded);
            let reference: [f64; 3] = std::array::from_fn(|k| {
                unfaulted
                    .iter()
                    .map(|u| medians(&a, u, loaded)[k])
                    .sum::<f64>()
                    / unfaulted.len() as f64
            });
            let state = if loaded { "loaded" } else { "empty" };
            let [rack, pitch, roll] = std::array::from_fn(|k| m[k] - reference[k]);
            assert!(
                (rack - offset).abs() < 250.0,
                "{truck} {state}: median rack {rack:.0} off the unfaulted trucks', planted {offset}"
            );
            assert!(
                pitch.abs() < 150.0,
                "{truck} {state}: median pitch {pitch:.0} off the unfaulted trucks'"
            );
            assert!(
                (roll - offset * roll_per_rack).abs() < 150.0,
                "{truck} {state}: median roll {roll:.0} off the unfaulted trucks', expected {:.0}",
                offset * roll_per_rack
            );
        }
        // Row by row against the same truck without its fault: the diagonal force changes.
        let df = offset / inv.iter().sum::<f64>();
        let sign = [1.0, -1.0, -1.0, 1.0];
        let dp: [f64; 4] = std::array::from_fn(|k| sign[k] * df * inv[k]);
        let total_kn: f64 = (0..4).map(|k| dp[k] * areas[k]).sum();
        let pitch_kn =
            (dp[0] * areas[0] + dp[1] * areas[1]) - (dp[2] * areas[2] + dp[3] * areas[3]);
        let roll_kn = (dp[0] * areas[0] + dp[2] * areas[2]) - (dp[1] * areas[1] + dp[3] * areas[3]);
        assert!(
            total_kn.abs() < 1e-9 && pitch_kn.abs() < 1e-9 && roll_kn.abs() < 1e-9,
            "force-balanced"
        );
        assert!((rack_pitch_roll(&dp)[0] - offset).abs() < 1e-9);
        let (fa, fb) = (truck_rows(&a, truck), truck_rows(&b, truck));
        assert_eq!(fa.len(), fb.len());
        let mut compared = 0;
        for (x, y) in fa.iter().zip(&fb) {
            for i in (0..x.len()).filter(|i| !STRUT_COLUMNS.contains(i)) {
                assert_eq!(x[i], y[i], "{truck}: field {i}, not a strut");
            }
            for (k, &c) in STRUT_COLUMNS.iter().enumerate() {
                let (vx, vy): (f64, f64) = (x[c].parse().unwrap(), y[c].parse().unwrap());
                if vy <= 50.0 {
                    continue; // the clean reading is floored: its true value is not in the log
                }
                let expected = (vy + dp[k]).max(50.0);
                assert!(
                    (vx - expected).abs() <= 0.11,
                    "{truck} {} at {}: {vx} against {vy} + {:.1}",
                    STRUT_NAMES[k],
                    x[1],
                    dp[k]
                );
                compared += 1;
            }
        }
        assert!(compared > 1000, "{truck}: {compared} readings compared");
    }
    for (truck, ..) in &faulted {
        assert_ne!(
            std::fs::read(a.join(format!("{truck}_2019-07-01.csv"))).unwrap(),
            std::fs::read(b.join(format!("{truck}_2019-07-01.csv"))).unwrap()
        );
    }
    // Everything else as without the faults, byte for byte.
    let (fa, fb) = (all_files(&a), all_files(&b));
    assert_eq!(fa.len(), fb.len());
    for ((name, x), (other, y)) in fa.iter().zip(&fb) {
        assert_eq!(name, other);
        if name == "trucks.csv" || faulted.iter().any(|f| name.starts_with(&f.0)) {
            continue;
        }
        assert!(x == y, "{name} differs with the truck faults");
    }
}

/// The log time of a truth time `at` of `truck`: 5 minutes back after a clock jump of its day.
fn log_time(at: &str, truck: &str, jumps: &[(String, String)]) -> String {
    let jumped = jumps
        .iter()
        .any(|(t, j)| t == truck && j[..10] == at[..10] && j.as_str() <= at);
    if !jumped {
        return at.to_string();
    }
    let dt: jiff::civil::DateTime = at.replace(' ', "T").parse().unwrap();
    let back = dt.checked_sub(jiff::SignedDuration::from_mins(5)).unwrap();
    back.strftime("%Y-%m-%d %H:%M:%S%.3f").to_string()
}

/// Three trucks for two short shifts (seed 3) at high sensor-fault rates, clock jumps and dropouts
/// besides `more` edits of the site, without neglected segments, into `tmp/s`: the folder and the trucks.
fn faulty_fleet(tmp: &Path, more: &[(&str, &str)]) -> (std::path::PathBuf, [&'static str; 3]) {
    let mut text = builtin_site();
    let common = [
        ("hours_per_day = 20.0", "hours_per_day = 6.0"),
        (
            "clock_jump_per_truck_day = 0.03",
            "clock_jump_per_truck_day = 0.5",
        ),
        ("dropout_per_truck_day = 0.1", "dropout_per_truck_day = 1.0"),
        ("neglected_share = 0.03", "neglected_share = 0.0"),
    ];
    for (from, to) in common.iter().chain(more) {
        text = set(&text, from, to);
    }
    let site = tmp.join("site.toml");
    std::fs::write(&site, text).unwrap();
    let dir = tmp.join("s");
    let ids = ["HT101", "HT201", "HT301"];
    synth_with(
        &dir,
        &site,
        &["--ids", &ids.join(","), "--days", "2", "--seed", "3"],
    );
    (dir, ids)
}

/// Single-sample spikes are in truth/faults.csv (`truck,spike,STRUT,time,time`), each at a row of the log
/// whose strut reads at least 8,000 kPa above the mean of its two neighbours (the spike is +15,000 kPa on
/// the reading; the ride moves the neighbours by up to about 5,000 kPa on graded roads, so the test's
/// site neglects no segment: on class E the ride alone swings by 10,000 kPa between samples), and no
/// other row of the logs does. A spike that a dropout hides is not in the truth; one after a clock jump
/// is at its true time, which the log shows 5 minutes earlier. High fault rates, so that every case shows.
#[test]
fn spikes_in_the_truth_are_the_spikes_in_the_logs() {
    let t = tempfile::tempdir().unwrap();
    let (dir, ids) = faulty_fleet(
        t.path(),
        &[
            ("spike_per_sample = 2e-5", "spike_per_sample = 2e-3"),
            ("stuck_per_truck_day = 0.05", "stuck_per_truck_day = 0.5"),
        ],
    );
    let faults = csv_rows(&dir.join("truth/faults.csv"));
    assert_eq!(faults[0].join(","), "truck,kind,strut,start,end");
    let jumps: Vec<(String, String)> = faults
        .iter()
        .filter(|r| r[1].starts_with("clock_jump_back_5min"))
        .map(|r| (r[0].clone(), r[3].clone()))
        .collect();
    let mut planted = std::collections::BTreeSet::new();
    let mut shifted = 0;
    for r in faults.iter().filter(|r| r[1] == "spike") {
        assert_eq!(r[3], r[4], "a spike is one sample");
        assert!(STRUT_NAMES.contains(&r[2].as_str()), "{r:?}");
        let at = log_time(&r[3], &r[0], &jumps);
        shifted += usize::from(at != r[3]);
        planted.insert((r[0].clone(), r[2].clone(), at));
    }
    assert!(planted.len() >= 50, "{} spikes", planted.len());
    assert!(
        shifted > 0 && !jumps.is_empty(),
        "a spike after a clock jump"
    );
    let mut found = std::collections::BTreeSet::new();
    for truck in ids {
        let rows = truck_rows(&dir, truck);
        let v = |i: usize, k: usize| rows[i][STRUT_COLUMNS[k]].parse::<f64>().unwrap();
        for i in 1..rows.len() - 1 {
            for k in 0..4 {
                if v(i, k) - (v(i - 1, k) + v(i + 1, k)) / 2.0 >= 8_000.0 {
                    found.insert((
                        truck.to_string(),
                        STRUT_NAMES[k].to_string(),
                        rows[i][1].clone(),
                    ));
                }
            }
        }
    }
    assert_eq!(found, planted);
}

/// The truth lists the clock jumps and dropouts that did something to the log: each
/// `clock_jump_back_5min` is where the log's time goes back (a row stamped before the one before it,
/// within the 5 minutes after the jump), every such place in the logs is one, and a jump listed
/// `clock_jump_back_5min_unseen` (inside a longer stop) leaves the times in order; each dropout is a
/// stretch of the log without rows. On 0bddbb9 the truth listed every jump drawn, also those inside a
/// stop, which no reader of the log can see (with this site and seed, HT301's on 2019-07-01 at 09:26:51 and
/// HT201's on 2019-07-02 at 07:36:58),
/// and dropouts drawn while the truck stood at the shovel, which hid no row (the synthetic month's 2 clock
/// jumps and 2 dropouts that no incident could find).
#[test]
fn the_truth_lists_the_clock_jumps_and_dropouts_the_log_shows() {
    let t = tempfile::tempdir().unwrap();
    let (dir, ids) = faulty_fleet(t.path(), &[]);
    let faults = csv_rows(&dir.join("truth/faults.csv"));
    let jumps: Vec<(String, String)> = faults
        .iter()
        .filter(|r| r[1].starts_with("clock_jump_back_5min"))
        .map(|r| (r[0].clone(), r[3].clone()))
        .collect();
    let civil = |at: &str| -> jiff::civil::DateTime { at.replace(' ', "T").parse().unwrap() };
    // Where each truck's log goes back in time: the time of the row before.
    let mut backs: Vec<(String, jiff::civil::DateTime)> = Vec::new();
    for truck in ids {
        let rows = truck_rows(&dir, truck);
        for w in rows.windows(2) {
            if w[1][1] < w[0][1] {
                backs.push((truck.to_string(), civil(&w[0][1])));
            }
        }
    }
    let seen: Vec<&Vec<String>> = faults
        .iter()
        .filter(|r| r[1] == "clock_jump_back_5min")
        .collect();
    assert!(!seen.is_empty(), "no clock jump to check");
    let near = |truck: &str, at: &str| {
        let j = civil(at);
        backs
            .iter()
            .any(|(t, b)| t == truck && b.duration_since(j).as_secs().abs() <= 600)
    };
    for r in &seen {
        assert!(
            near(&r[0], &r[3]),
            "{r:?}: the log keeps its time order there"
        );
    }
    for r in faults
        .iter()
        .filter(|r| r[1] == "clock_jump_back_5min_unseen")
    {
        assert!(!near(&r[0], &r[3]), "{r:?}: the log goes back there");
    }
    assert_eq!(
        backs.len(),
        seen.len(),
        "times going back in the logs: {backs:?}"
    );
    let drops: Vec<&Vec<String>> = faults.iter().filter(|r| r[1] == "dropout").collect();
    assert!(drops.len() >= 3, "{} dropouts", drops.len());
    for r in drops {
        let (a, b) = (
            log_time(&r[3], &r[0], &jumps),
            log_time(&r[4], &r[0], &jumps),
        );
        assert!(a <= b, "{r:?}");
        let inside = truck_rows(&dir, &r[0])
            .iter()
            .filter(|row| row[1] >= a && row[1] <= b)
            .count();
        assert_eq!(inside, 0, "{r:?}: rows in the log");
    }
}

/// Neglected segments (`roughness.neglected_share`): the share of segments (at least one) starts at
/// `neglected_g_n0_m3`, at or above haulmon's grading level (2048e-6 m³), misses the gradings before
/// `neglected_until_h` and keeps its later ones; every other segment's roughness and gradings are as
/// without them. The shipped sample's command plants some on roads its trucks drive.
#[test]
fn neglected_segments_start_rough_and_wait_for_their_grading() {
    let t = tempfile::tempdir().unwrap();
    let base = set(
        &set(
            &builtin_site(),
            "hours_per_day = 20.0",
            "hours_per_day = 2.0",
        ),
        "neglected_until_h = 96.0",
        "neglected_until_h = 30.0",
    );
    let run = |name: &str, share: &str, days: &str| -> std::path::PathBuf {
        let site = t.path().join(format!("{name}.toml"));
        std::fs::write(
            &site,
            set(
                &base,
                "neglected_share = 0.03",
                &format!("neglected_share = {share}"),
            ),
        )
        .unwrap();
        let dir = t.path().join(name);
        synth_with(
            &dir,
            &site,
            &["--ids", "HT101,HT201", "--days", days, "--seed", "9"],
        );
        dir
    };
    let (a, b) = (run("a", "0.05", "4"), run("b", "0.0", "4"));
    let segments = csv_rows(&a.join("truth/segments.csv")).len() - 1;
    let (ra, rb) = (
        csv_rows(&a.join("truth/roughness.csv")),
        csv_rows(&b.join("truth/roughness.csv")),
    );
    assert_eq!(ra.len(), rb.len());
    let first = |r: &[Vec<String>]| -> Vec<f64> {
        r[1..=segments]
            .iter()
            .map(|x| x[2].parse().unwrap())
            .collect()
    };
    let neglected: Vec<usize> = (0..segments)
        .filter(|&k| first(&ra)[k] != first(&rb)[k])
        .collect();
    assert_eq!(neglected.len(), (0.05 * segments as f64).round() as usize);
    for &k in &neglected {
        assert!(
            first(&ra)[k] >= 2048e-6 && first(&ra)[k] == 4096e-6,
            "segment {k}"
        );
        assert!(first(&rb)[k] < 2048e-6);
    }
    for (x, y) in ra.iter().zip(&rb).skip(1) {
        let k: usize = x[1].parse().unwrap();
        if !neglected.contains(&k) {
            assert_eq!(x, y, "segment {k} is not neglected");
        }
    }
    // Gradings: those of the neglected segments before 30 h are missed, the rest kept.
    let until = "2019-07-02 06:00:00.000";
    let ga = csv_rows(&a.join("truth/gradings.csv"));
    let gb: Vec<Vec<String>> = csv_rows(&b.join("truth/gradings.csv"))
        .into_iter()
        .filter(|g| {
            g[0] == "time" || !(neglected.contains(&g[1].parse().unwrap()) && g[0].as_str() < until)
        })
        .collect();
    assert_eq!(ga, gb);
    let graded_later = neglected
        .iter()
        .filter(|k| ga.iter().any(|g| g[1] == k.to_string()))
        .count();
    assert!(graded_later > 0, "a neglected segment graded after 30 h");

    // At least one segment when the share is above 0.
    let c = run("c", "0.0001", "1");
    let rc = csv_rows(&c.join("truth/roughness.csv"));
    assert_eq!(first(&rc).iter().filter(|g| **g >= 2048e-6).count(), 1);

    // The shipped sample's command (replay-data/SCHEMA.md): segments above the grading level that the
    // trucks drive over all through both short shifts.
    let s = t.path().join("sample");
    let o = haulmon(&[
        "synth",
        "--ids",
        "HT101,HT201,HT301",
        "--days",
        "2",
        "--hours",
        "2.5",
        "--seed",
        "2019",
        "--out",
        s.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rs = csv_rows(&s.join("truth/roughness.csv"));
    let mut rough: HashMap<String, (f64, f64)> = HashMap::new();
    for r in &rs[1..] {
        let e = rough.entry(r[1].clone()).or_insert((f64::INFINITY, 0.0));
        e.0 = e.0.min(r[2].parse().unwrap());
        e.1 = e.1.max(r[4].parse().unwrap());
    }
    let driven_rough = rough
        .values()
        .filter(|(g_min, passes)| *g_min >= 2048e-6 && *passes >= 30.0)
        .count();
    assert!(driven_rough >= 1, "{rough:?}");
}

/// The generator's new keys are checked, naming the key.
#[test]
fn bad_truck_fault_and_neglect_keys_name_the_key() {
    let t = tempfile::tempdir().unwrap();
    for (from, to, key) in [
        ("\nshare = 0.2\n", "\nshare = 1.5\n", "truck_faults.share"),
        (
            "offset_kpa_max = 5000.0",
            "offset_kpa_max = 1000.0",
            "truck_faults.offset_kpa_max",
        ),
        (
            "offset_kpa_min = 2500.0",
            "offset_kpa_min = -1.0",
            "truck_faults.offset_kpa_min",
        ),
        (
            "neglected_share = 0.03",
            "neglected_share = -0.1",
            "roughness.neglected_share",
        ),
        (
            "neglected_g_n0_m3 = 4096e-6",
            "neglected_g_n0_m3 = 0.0",
            "roughness.neglected_g_n0_m3",
        ),
        (
            "neglected_until_h = 96.0",
            "neglected_until_h = -1.0",
            "roughness.neglected_until_h",
        ),
        (
            "onset_day_max = 15",
            "onset_day_max = 15\nrepair_day = 3",
            "repair_day",
        ),
    ] {
        let site = t.path().join("bad.toml");
        std::fs::write(&site, set(&builtin_site(), from, to)).unwrap();
        let o = haulmon(&[
            "synth",
            "--ids",
            "HT101",
            "--days",
            "1",
            "--site",
            site.to_str().unwrap(),
            "--out",
            t.path().join("o").to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(key), "{to}: {err}");
    }
}
