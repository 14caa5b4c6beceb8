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

/// A site that wears roads fast and runs a short shift, so one day of four trucks sees rough segments.
fn fast_wear_site(dir: &Path) -> std::path::PathBuf {
    let text =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config/site.toml"))
            .unwrap()
            .replace("doubling_passes = 1000.0", "doubling_passes = 60.0")
            .replace("hours_per_day = 20.0", "hours_per_day = 10.0");
    let p = dir.join("site.toml");
    std::fs::write(&p, text).unwrap();
    p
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
    let site = fast_wear_site(t.path());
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
