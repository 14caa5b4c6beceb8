//! Synthetic fleets for `haulmon synth`: physics-based synthetic fleet logs with ground truth (docs/SYNTH.md).
//!
//! A mine of routes cut into segments whose roughness grows with traffic and resets when a grader passes;
//! trucks of the configured fleet cycling load → haul → dump → return, one VIMS sample every 30 ft; strut
//! pressures = static strut forces of the full-truck multibody model for the cycle's payload and load
//! position + its dynamic response to the segment's roughness (`response`); sensor faults at low rates.
//! All trucks advance together in time order, so segment wear and grading are shared. Output streams to
//! disk (one file per truck per day, as VIMS exports come) with the ground truth beside it. Deterministic:
//! the same seed gives byte-identical files.

pub mod gen_log;
mod text;
mod writer;

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::rc::Rc;

use crate::gen_log::civil_add_days;
use crate::text::local_text;
use crate::writer::{LogWriter, Row};
use haulmon_core::config::Config;
use haulmon_core::site::{Route, Site};
use haulmon_models::mbd::response::{self, Response};
use haulmon_models::mbd::trucks::{build, Loading, TruckKind};
use haulmon_models::rng::Rng;
use haulmon_models::road_profile::RoadClass;

/// 30 ft between VIMS samples.
const SAMPLE_SPACING_M: f64 = 9.144;

#[derive(Debug, Clone)]
pub struct SynthSpec {
    /// Equipment ids from the configured fleet.
    pub trucks: Vec<String>,
    pub days: u32,
    pub start: (i32, u32, u32),
    pub seed: u64,
    pub file_per_day: bool,
}

#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct SynthReport {
    pub files: Vec<String>,
    pub rows: u64,
    pub dropped_rows: u64,
    pub cycles: u64,
    pub gradings: u64,
    pub truth_dir: String,
}

#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    #[error("{0}")]
    Spec(String),
    #[error(transparent)]
    Lookup(#[from] haulmon_core::config::LookupError),
    #[error("cannot write {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

pub(crate) fn io_err(path: &Path) -> impl Fn(std::io::Error) -> SynthError + '_ {
    move |source| SynthError::Io {
        path: path.display().to_string(),
        source,
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Loading { until_ms: i64 },
    Hauling,
    Dumping { until_ms: i64 },
    Returning,
    OffShift { until_ms: i64 },
    Done,
}

struct Segment {
    g_n0: f64,
    passes: f64,
    next_grading_ms: i64,
    late: bool,
    /// A neglected segment (`roughness.neglected_share`): its gradings before this time are missed.
    neglected_until_ms: Option<i64>,
}

/// A truck fault (`[truck_faults]`, ground truth in truth/trucks.csv): a static diagonal warp of the
/// frame (a strut charge or ride height fault) from `from_ms` to the end of the run. It moves load from
/// one diagonal to the other, force-balanced: strut forces +dF on LF and RR, -dF on RF and LR (dF < 0:
/// the other way), so that total load, pitch moment and roll moment stay as they are, and the rack
/// (LF + RR) - (RF + LR), in kPa, moves by `rack_kpa`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Warp {
    rack_kpa: f64,
    from_ms: i64,
}

/// The sign of a warp's force change on each strut ([`haulmon_core::sample::STRUTS`] order): + on the
/// LF-RR diagonal, - on the RF-LR one.
const WARP_SIGN: [f64; 4] = [1.0, -1.0, -1.0, 1.0];

impl Warp {
    /// The diagonal force change dF, kN, that moves the rack by `rack_kpa` on struts of these areas:
    /// the rack moves by dF (1/A_lf + 1/A_rf + 1/A_lr + 1/A_rr), 2 dF (1/A_f + 1/A_r) for equal
    /// struts on each axle.
    fn force_kn(&self, areas_m2: &[f64; 4]) -> f64 {
        self.rack_kpa / areas_m2.iter().map(|a| 1.0 / a).sum::<f64>()
    }
}

/// A truck-day's sensor faults (ground truth in truth/faults.csv), and what each did to the log: a fault
/// drawn in a time the truck logs nothing (standing at the shovel, off shift) leaves no mark on it, and
/// the truth lists only faults that left one.
#[derive(Debug, Clone, Default)]
struct DayFaults {
    stuck: Option<(usize, i64, i64)>,
    stuck_value: Option<f64>,
    dropout: Option<(i64, i64)>,
    clock_jump_at: Option<i64>,
    /// The first and last rows (true times) the stuck sensor held, and the dropout hid.
    stuck_rows: Option<(i64, i64)>,
    hidden_rows: Option<(i64, i64)>,
    /// Whether the first row after the jump is stamped before the row before it: a jump back within a
    /// longer stop leaves the log's times in order, and nothing to see.
    jump_went_back: Option<bool>,
}

/// Widen a window of rows by the row at `now`.
fn take_row(rows: &mut Option<(i64, i64)>, now: i64) {
    *rows = Some(rows.map_or((now, now), |(a, _)| (a, now)));
}

struct TruckSim {
    /// In `SynthSpec::trucks`.
    index: u32,
    id: String,
    model: String,
    /// The route driven today, and the one given at the start (driven whenever it is open).
    route: usize,
    home_route: usize,
    rng: Rng,
    /// Position noise: its own stream (so that a noiseless site draws nothing), and its current
    /// offset, which wanders like a GNSS fix's multipath error (first order, correlation 0.9 per sample).
    gps_rng: Rng,
    gps_offset: [f64; 2],
    service_h: f64,
    odometer_m: f64,
    overloader: bool,
    cg_left_m: f64,
    phase: Phase,
    last_ms: i64,
    s_m: f64,
    loaded: bool,
    payload_fraction: f64,
    static_kn: [f64; 4],
    areas_m2: [f64; 4],
    speed_noise: f64,
    cycle_start_ms: i64,
    day: u32,
    faults: DayFaults,
    /// The time stamped on its last row (a clock jump stamps rows 5 minutes early).
    last_stamp_ms: Option<i64>,
    payload_t: f64,
    /// The day of the file its rows go to, once one is open (0 for the one file of `--single-file`).
    file_day: Option<u32>,
    warp: Option<Warp>,
}

struct Truth {
    roughness: BufWriter<File>,
    gradings: BufWriter<File>,
    cycles: BufWriter<File>,
    faults: BufWriter<File>,
}

pub fn generate(
    config: &Config,
    site: &Site,
    spec: &SynthSpec,
    out: &Path,
) -> Result<SynthReport, SynthError> {
    if spec.trucks.is_empty() {
        return Err(SynthError::Spec("no trucks to generate".into()));
    }
    for id in &spec.trucks {
        if !config.fleet.contains_key(id) {
            return Err(SynthError::Spec(format!(
                "truck `{id}` is not in the configured fleet"
            )));
        }
    }
    if spec.days == 0 {
        return Err(SynthError::Spec("--days must be at least 1".into()));
    }
    check_generator_keys(site)?;
    if site.routes.is_empty() {
        return Err(SynthError::Spec(
            "the site has no [[routes]] to drive (a learned road network has only [[roads]]; \
             synth needs a site file with routes, docs/SYNTH.md)"
                .into(),
        ));
    }
    let truth_dir = out.join("truth");
    std::fs::create_dir_all(&truth_dir).map_err(io_err(&truth_dir))?;
    // Routes and segments.
    let mut routes = Vec::new();
    let mut first = 0;
    for r in &site.routes {
        let route = Route::new(r, &site.section, site.segment_length_m, first);
        if !config.road_sections.contains_key(&route.section) {
            return Err(SynthError::Spec(format!(
                "route `{}`: unknown road section `{}`",
                route.name, route.section
            )));
        }
        first += route.segments;
        routes.push(route);
    }
    let mut site_rng = Rng::new(spec.seed ^ 0x5EED_517E);
    let interval_ms = (site.roughness.grading_interval_h * 3_600_000.0) as i64;
    let mut segments: Vec<Segment> = Vec::new();
    for r in &routes {
        for _ in 0..r.segments {
            let late = site_rng.uniform() < site.roughness.late_share;
            // Stagger first gradings along the route over one interval; start between graded and doubled.
            let stagger = (site_rng.uniform() * interval_ms as f64) as i64;
            segments.push(Segment {
                g_n0: site.roughness.graded_g_n0_m3 * (1.0 + site_rng.uniform()),
                passes: 0.0,
                next_grading_ms: stagger
                    + if late {
                        (site.roughness.late_factor - 1.0).max(0.0) as i64 * interval_ms
                    } else {
                        0
                    },
                late,
                neglected_until_ms: None,
            });
        }
    }
    neglect_segments(&mut segments, site, spec.seed);
    write_segments(&truth_dir, &routes)?;
    write_centre_lines(&truth_dir, site)?;
    // Response libraries, one per distinct truck model in use; a model whose truck data and dynamics
    // equal an earlier one's (the 793 variants) rides exactly as it does and shares its library.
    let ids = &spec.trucks;
    let mut libraries: HashMap<String, Rc<Response>> = HashMap::new();
    for id in ids {
        let model = &config.fleet[id];
        if libraries.contains_key(model) {
            continue;
        }
        let twin = libraries.iter().find(|(other, _)| {
            config.truck_models.get(*other) == config.truck_models.get(model)
                && config.dynamics.get(*other) == config.dynamics.get(model)
        });
        let lib = match twin {
            Some((_, lib)) => lib.clone(),
            None => Rc::new(config.response_library(model, &routes[0].section, spec.seed)?),
        };
        libraries.insert(model.clone(), lib);
    }
    // Truck roles: overloaders and off-centre loaders, distinct, chosen by the seed.
    let mut order: Vec<usize> = (0..ids.len()).collect();
    for i in (1..order.len()).rev() {
        let j = (site_rng.next_u64() % (i as u64 + 1)) as usize;
        order.swap(i, j);
    }
    let n_over = (site.payload.overloader_share * ids.len() as f64).round() as usize;
    let n_imb = (site.payload.imbalanced_share * ids.len() as f64).round() as usize;
    let overloaders: Vec<usize> = order.iter().take(n_over).copied().collect();
    let imbalanced: Vec<usize> = order.iter().skip(n_over).take(n_imb).copied().collect();
    let warps = draw_warps(site, spec, ids.len(), |i| {
        overloaders.contains(&i) || imbalanced.contains(&i)
    });
    let mut trucks_csv = String::from(
        "truck,model,route,overloader,imbalanced,cg_left_m,truck_fault,rack_offset_kpa,fault_from\n",
    );
    let mut trucks: Vec<TruckSim> = Vec::new();
    for (i, id) in ids.iter().enumerate() {
        let model = config.fleet[id].clone();
        let route = i % routes.len();
        let cg_left_m = if imbalanced.contains(&i) {
            site.payload.imbalance_left_m
        } else {
            0.0
        };
        let overloader = overloaders.contains(&i);
        let warp = warps[i];
        let (fault, rack_offset, fault_from) = match warp {
            Some(w) => (
                "warp",
                format!("{:.1}", w.rack_kpa),
                local_text(spec.start, w.from_ms),
            ),
            None => ("", "0".to_string(), String::new()),
        };
        trucks_csv += &format!(
            "{id},{model},{},{overloader},{},{cg_left_m},{fault},{rack_offset},{fault_from}\n",
            routes[route].name,
            cg_left_m != 0.0
        );
        let mut rng = Rng::new(spec.seed.wrapping_mul(7_919).wrapping_add(i as u64 + 1));
        let sh0 = config
            .mlr
            .predictors
            .iter()
            .find(|p| p.truck_model == model && p.load_state == "loaded")
            .and_then(|p| p.centres.sh)
            .map_or(8_000.0, |c| (c - 1_000.0).max(0.0));
        let start_ms = 6 * 3_600_000 + (i as i64) * 97_000;
        trucks.push(TruckSim {
            index: i as u32,
            id: id.clone(),
            model,
            route,
            home_route: route,
            gps_rng: Rng::new(spec.seed ^ 0x6E55_0000 ^ (i as u64 + 1).wrapping_mul(0x9E37_79B9)),
            gps_offset: [0.0; 2],
            service_h: sh0 + 2_000.0 * rng.uniform(),
            rng,
            odometer_m: 0.0,
            overloader,
            cg_left_m,
            phase: Phase::OffShift { until_ms: start_ms },
            last_ms: 0,
            s_m: 0.0,
            loaded: false,
            payload_fraction: 0.0,
            static_kn: [0.0; 4],
            areas_m2: [1.0; 4],
            speed_noise: 0.0,
            cycle_start_ms: 0,
            day: 0,
            faults: DayFaults::default(),
            last_stamp_ms: None,
            payload_t: 0.0,
            file_day: None,
            warp,
        });
    }
    std::fs::write(truth_dir.join("trucks.csv"), trucks_csv).map_err(io_err(&truth_dir))?;
    let open = |name: &str, header: &str| -> Result<BufWriter<File>, SynthError> {
        let p = truth_dir.join(name);
        let mut w = BufWriter::new(File::create(&p).map_err(io_err(&p))?);
        writeln!(w, "{header}").map_err(io_err(&p))?;
        Ok(w)
    };
    let mut truth = Truth {
        roughness: open(
            "roughness.csv",
            "hour,segment,g_n0_m3,class,passes_since_grading",
        )?,
        gradings: open("gradings.csv", "time,segment,late")?,
        cycles: open("cycles.csv", "truck,start,end,payload_t,payload_ratio")?,
        faults: open("faults.csv", "truck,kind,strut,start,end")?,
    };

    let end_ms = spec.days as i64 * 86_400_000;
    let mut report = SynthReport {
        truth_dir: truth_dir.display().to_string(),
        ..Default::default()
    };
    let mut heap: BinaryHeap<Reverse<(i64, usize)>> = trucks
        .iter()
        .enumerate()
        .map(|(i, _)| Reverse((0, i)))
        .collect();
    let mut next_snapshot_ms = 6 * 3_600_000;
    let mut files = Vec::new();
    let mut writer = LogWriter::spawn(ids.clone(), spec.start);
    while let Some(Reverse((now, ti))) = heap.pop() {
        if now >= end_ms {
            continue;
        }
        // Site processes up to `now`: gradings and hourly roughness snapshots.
        while next_snapshot_ms <= now {
            for (k, sg) in segments.iter().enumerate() {
                writeln!(
                    truth.roughness,
                    "{},{k},{:.6e},{},{:.0}",
                    local_text(spec.start, next_snapshot_ms),
                    sg.g_n0,
                    RoadClass::classify(sg.g_n0).letter(),
                    sg.passes
                )
                .map_err(io_err(&truth_dir))?;
            }
            next_snapshot_ms += 3_600_000;
        }
        for (k, sg) in segments.iter_mut().enumerate() {
            while sg.next_grading_ms <= now {
                // A neglected segment misses its gradings until its time is up (the schedule and its
                // draws go on as for any segment, so that the other segments' gradings stay as they are).
                let missed = sg
                    .neglected_until_ms
                    .is_some_and(|until| sg.next_grading_ms < until);
                if !missed {
                    writeln!(
                        truth.gradings,
                        "{},{k},{}",
                        local_text(spec.start, sg.next_grading_ms),
                        sg.late
                    )
                    .map_err(io_err(&truth_dir))?;
                    report.gradings += 1;
                    sg.g_n0 = site.roughness.graded_g_n0_m3;
                    sg.passes = 0.0;
                }
                let late = sg.late && site_rng.uniform() < 0.5;
                sg.next_grading_ms += interval_ms
                    * if late {
                        site.roughness.late_factor.max(1.0) as i64
                    } else {
                        1
                    };
            }
        }
        let t = &mut trucks[ti];
        let route = &routes[t.route];
        let next = step_truck(
            t,
            route,
            &mut segments,
            site,
            spec,
            config,
            &libraries,
            now,
            &mut truth,
            &mut report,
            out,
            &mut files,
            &mut writer,
        )?;
        if let Some(n) = next {
            heap.push(Reverse((n, ti)));
        }
    }
    writer.finish()?;
    for t in &trucks {
        write_day_faults(t, spec, &mut truth)?;
    }
    for w in [
        &mut truth.roughness,
        &mut truth.gradings,
        &mut truth.cycles,
        &mut truth.faults,
    ] {
        w.flush().map_err(io_err(&truth_dir))?;
    }
    report.files = files
        .iter()
        .map(|p: &PathBuf| p.display().to_string())
        .collect();
    Ok(report)
}

/// The generator's keys that the site parser takes as they come (`[truck_faults]`, the neglected
/// segments of `[roughness]`): the first impossible value, naming the key.
fn check_generator_keys(site: &Site) -> Result<(), SynthError> {
    let bad = |m: String| Err(SynthError::Spec(format!("site: {m}")));
    let r = &site.roughness;
    let f = &site.truck_faults;
    for (k, v) in [
        ("roughness.neglected_share", r.neglected_share),
        ("truck_faults.share", f.share),
    ] {
        if !(0.0..=1.0).contains(&v) {
            return bad(format!("`{k}` must be a share between 0 and 1, got {v}"));
        }
    }
    if !(r.neglected_g_n0_m3.is_finite() && r.neglected_g_n0_m3 > 0.0) {
        return bad(format!(
            "`roughness.neglected_g_n0_m3` must be a positive number, got {}",
            r.neglected_g_n0_m3
        ));
    }
    if !(r.neglected_until_h.is_finite() && r.neglected_until_h >= 0.0) {
        return bad(format!(
            "`roughness.neglected_until_h` must be zero or a positive number, got {}",
            r.neglected_until_h
        ));
    }
    if !(f.offset_kpa_min.is_finite() && f.offset_kpa_min >= 0.0) {
        return bad(format!(
            "`truck_faults.offset_kpa_min` must be zero or a positive number (the size of the rack offset; its sign is drawn), got {}",
            f.offset_kpa_min
        ));
    }
    if !(f.offset_kpa_max.is_finite() && f.offset_kpa_max >= f.offset_kpa_min) {
        return bad(format!(
            "`truck_faults.offset_kpa_max` must be a number not below `offset_kpa_min` ({}), got {}",
            f.offset_kpa_min, f.offset_kpa_max
        ));
    }
    Ok(())
}

/// Neglected segments (`roughness.neglected_share`, at least one when it is above 0), chosen from a
/// random stream of their own: they start at `neglected_g_n0_m3` and miss their gradings before
/// `neglected_until_h`.
fn neglect_segments(segments: &mut [Segment], site: &Site, seed: u64) {
    let r = &site.roughness;
    if r.neglected_share <= 0.0 || segments.is_empty() {
        return;
    }
    let n = ((r.neglected_share * segments.len() as f64).round() as usize).clamp(1, segments.len());
    let mut rng = Rng::new(seed ^ 0x4E61_EC7E_D0AD_0002);
    let mut order: Vec<usize> = (0..segments.len()).collect();
    for i in 0..n {
        let j = i + (rng.next_u64() % (order.len() - i) as u64) as usize;
        order.swap(i, j);
    }
    let until_ms = (r.neglected_until_h * 3_600_000.0) as i64;
    for &k in &order[..n] {
        segments[k].g_n0 = r.neglected_g_n0_m3;
        segments[k].neglected_until_ms = Some(until_ms);
    }
}

/// Truck faults (`[truck_faults]`: diagonal warps), per truck, from a random stream of their own: a
/// `share` of the trucks (rounded), taken first from those without another role (`busy`), then, when
/// the fleet is too small, from the others; for each a sign (the diagonal loaded up), a rack offset in
/// the range and an onset.
fn draw_warps(
    site: &Site,
    spec: &SynthSpec,
    n_trucks: usize,
    busy: impl Fn(usize) -> bool,
) -> Vec<Option<Warp>> {
    let f = &site.truck_faults;
    let mut faults = vec![None; n_trucks];
    let n = ((f.share * n_trucks as f64).round() as usize).min(n_trucks);
    if n == 0 {
        return faults;
    }
    let mut rng = Rng::new(spec.seed ^ 0xF417_5C4A_26E0_0001);
    let mut shuffled = |mut v: Vec<usize>| {
        for i in (1..v.len()).rev() {
            let j = (rng.next_u64() % (i as u64 + 1)) as usize;
            v.swap(i, j);
        }
        v
    };
    let free = shuffled((0..n_trucks).filter(|&i| !busy(i)).collect());
    let others = shuffled((0..n_trucks).filter(|&i| busy(i)).collect());
    let mut chosen: Vec<usize> = free.into_iter().chain(others).take(n).collect();
    chosen.sort_unstable();
    let last_day = f.onset_day_max.min(spec.days.saturating_sub(1));
    for i in chosen {
        let sign = if rng.uniform() < 0.5 { 1.0 } else { -1.0 };
        let size = f.offset_kpa_min + rng.uniform() * (f.offset_kpa_max - f.offset_kpa_min);
        let day = rng.next_u64() % (last_day as u64 + 1);
        let within_shift = rng.uniform() * site.hours_per_day * 3_600_000.0;
        let from_ms = if day == 0 {
            0
        } else {
            day as i64 * 86_400_000 + 6 * 3_600_000 + within_shift as i64
        };
        faults[i] = Some(Warp {
            rack_kpa: sign * size,
            from_ms,
        });
    }
    faults
}

fn write_segments(dir: &Path, routes: &[Route]) -> Result<(), SynthError> {
    let mut s = String::from("segment,route,index,x0,y0,x1,y1,length_m,section\n");
    for r in routes {
        for k in 0..r.segments {
            let (a, _) = r.at(k as f64 * r.segment_length_m);
            let (b, _) = r.at((k + 1) as f64 * r.segment_length_m);
            s += &format!(
                "{},{},{k},{:.1},{:.1},{:.1},{:.1},{:.2},{}\n",
                r.first_segment + k,
                r.name,
                a[0],
                a[1],
                b[0],
                b[1],
                r.segment_length_m,
                r.section
            );
        }
    }
    std::fs::write(dir.join("segments.csv"), s).map_err(io_err(dir))
}

/// The routes' centre lines as driven, with the days they are open (truth/centre_lines.csv), the
/// reference `haulmon site learn` is checked against.
fn write_centre_lines(dir: &Path, site: &Site) -> Result<(), SynthError> {
    let mut s = String::from("route,point,x_m,y_m,z_m,open_day,close_day\n");
    for r in &site.routes {
        let day = |d: Option<u32>| d.map_or(String::new(), |d| d.to_string());
        for (k, p) in r.points.iter().enumerate() {
            s += &format!(
                "{},{k},{:.1},{:.1},{:.1},{},{}\n",
                r.name,
                p[0],
                p[1],
                p[2],
                day(r.open_day),
                day(r.close_day)
            );
        }
    }
    std::fs::write(dir.join("centre_lines.csv"), s).map_err(io_err(dir))
}

/// Advance one truck at time `now`; returns when it next needs attention.
#[allow(clippy::too_many_arguments)]
fn step_truck(
    t: &mut TruckSim,
    route: &Route,
    segments: &mut [Segment],
    site: &Site,
    spec: &SynthSpec,
    config: &Config,
    libs: &HashMap<String, Rc<Response>>,
    now: i64,
    truth: &mut Truth,
    report: &mut SynthReport,
    out: &Path,
    files: &mut Vec<PathBuf>,
    writer: &mut LogWriter,
) -> Result<Option<i64>, SynthError> {
    let on_shift = !matches!(t.phase, Phase::OffShift { .. } | Phase::Done);
    if on_shift {
        t.service_h += (now - t.last_ms).max(0) as f64 / 3_600_000.0;
    }
    t.last_ms = now;
    // The shift that is running (it may continue past midnight): set when the truck-day starts.
    let shift_start = t.day as i64 * 86_400_000 + 6 * 3_600_000;
    let shift_end = shift_start + (site.hours_per_day * 3_600_000.0) as i64;
    match t.phase {
        Phase::Done => Ok(None),
        Phase::OffShift { until_ms } => {
            if now < until_ms {
                return Ok(Some(until_ms));
            }
            start_day(t, site, spec, now, truth)?;
            if !choose_route(t, site) {
                // Every route is closed today: the truck stays parked until tomorrow's shift.
                return Ok(off_until(t, spec, shift_start + 86_400_000));
            }
            begin_loading(t, site, config, now);
            Ok(Some(match t.phase {
                Phase::Loading { until_ms } => until_ms,
                _ => now,
            }))
        }
        Phase::Loading { until_ms } => {
            if now < until_ms {
                return Ok(Some(until_ms));
            }
            t.phase = Phase::Hauling;
            t.loaded = true;
            t.s_m = 0.0;
            t.cycle_start_ms = now;
            let fraction = t.payload_fraction;
            set_static(t, config, fraction);
            t.payload_t = fraction * config.truck_models[&t.model].rated_payload_t;
            Ok(Some(now))
        }
        Phase::Dumping { until_ms } => {
            if now < until_ms {
                return Ok(Some(until_ms));
            }
            t.phase = Phase::Returning;
            t.loaded = false;
            t.s_m = route.length_m();
            set_static(t, config, 0.0);
            Ok(Some(now))
        }
        Phase::Hauling | Phase::Returning => {
            let forward = t.phase == Phase::Hauling;
            let kmh = emit_sample(
                t, route, segments, site, spec, libs, now, truth, report, out, files, writer,
            )?;
            let v = kmh / 3.6;
            let dt_ms = (SAMPLE_SPACING_M / v * 1000.0).round().max(1.0) as i64;
            t.odometer_m += SAMPLE_SPACING_M;
            let s_next = if forward {
                t.s_m + SAMPLE_SPACING_M
            } else {
                t.s_m - SAMPLE_SPACING_M
            };
            // A pass counts on the segment being left.
            let seg_now = route.segment_at(t.s_m);
            let seg_next = route.segment_at(s_next.clamp(0.0, route.length_m()));
            if seg_now != seg_next {
                segments[seg_now].passes += 1.0;
                grow(&mut segments[seg_now], site);
            }
            t.s_m = s_next;
            let next = now + dt_ms;
            if forward && t.s_m >= route.length_m() {
                segments[seg_next].passes += 1.0;
                grow(&mut segments[seg_next], site);
                let ratio = t.payload_fraction;
                let rated = config.truck_models[&t.model].rated_payload_t;
                writeln!(
                    truth.cycles,
                    "{},{},{},{:.1},{:.4}",
                    t.id,
                    local_text(spec.start, t.cycle_start_ms),
                    local_text(spec.start, next),
                    ratio * rated,
                    ratio
                )
                .map_err(io_err(out))?;
                report.cycles += 1;
                t.phase = Phase::Dumping {
                    until_ms: next + 60_000 + (t.rng.uniform() * 60_000.0) as i64,
                };
                return Ok(Some(next));
            }
            if !forward && t.s_m <= 0.0 {
                segments[seg_next].passes += 1.0;
                grow(&mut segments[seg_next], site);
                if next >= shift_end {
                    // Next shift at 06:00 plus a few minutes, so trucks do not start in lockstep.
                    let tomorrow = shift_start + 86_400_000 + (t.rng.uniform() * 600_000.0) as i64;
                    return Ok(off_until(t, spec, tomorrow));
                }
                begin_loading(t, site, config, next);
                return Ok(Some(next));
            }
            Ok(Some(next))
        }
    }
}

/// Off shift until `tomorrow`, or done when that is past the last day; when the truck next needs attention.
fn off_until(t: &mut TruckSim, spec: &SynthSpec, tomorrow: i64) -> Option<i64> {
    if tomorrow >= spec.days as i64 * 86_400_000 {
        t.phase = Phase::Done;
        None
    } else {
        t.phase = Phase::OffShift { until_ms: tomorrow };
        Some(tomorrow)
    }
}

/// The route of the truck-day starting: its home route while that is open, else one of the open ones
/// (spread by the truck's index); false when every route is closed.
fn choose_route(t: &mut TruckSim, site: &Site) -> bool {
    let open: Vec<usize> = (0..site.routes.len())
        .filter(|&r| site.routes[r].open_on(t.day))
        .collect();
    if open.is_empty() {
        return false;
    }
    t.route = if open.contains(&t.home_route) {
        t.home_route
    } else {
        open[t.home_route % open.len()]
    };
    true
}

fn grow(sg: &mut Segment, site: &Site) {
    let r = &site.roughness;
    sg.g_n0 = (sg.g_n0 * 2f64.powf(1.0 / r.doubling_passes)).min(r.max_g_n0_m3);
}

/// Faults of a new truck-day, drawn at its start and written to the ground truth.
fn start_day(
    t: &mut TruckSim,
    site: &Site,
    spec: &SynthSpec,
    now: i64,
    truth: &mut Truth,
) -> Result<(), SynthError> {
    t.day = now.div_euclid(86_400_000) as u32;
    let f = &site.faults;
    let shift_ms = site.hours_per_day * 3_600_000.0;
    let window = |rng: &mut Rng, min_ms: f64, span_ms: f64| {
        let a = now + (rng.uniform() * shift_ms * 0.85) as i64;
        (a, a + (min_ms + rng.uniform() * span_ms) as i64)
    };
    write_day_faults(t, spec, truth)?;
    t.faults = DayFaults::default();
    if t.rng.uniform() < f.stuck_per_truck_day {
        let (a, b) = window(&mut t.rng, 1_800_000.0, 5_400_000.0);
        let strut = (t.rng.next_u64() % 4) as usize;
        t.faults.stuck = Some((strut, a, b));
    }
    if t.rng.uniform() < f.dropout_per_truck_day {
        t.faults.dropout = Some(window(&mut t.rng, 120_000.0, 780_000.0));
    }
    if t.rng.uniform() < f.clock_jump_per_truck_day {
        let (a, _) = window(&mut t.rng, 0.0, 0.0);
        t.faults.clock_jump_at = Some(a);
    }
    Ok(())
}

/// The truth rows of the truck-day's stuck, dropout and clock-jump faults that did something to the log:
/// a stuck sensor over the rows it held, a dropout over the rows it hid, a clock jump at its moment (apart
/// when it did not send the log's time back). Written when the day is over (the next one starts, or the
/// run ends).
fn write_day_faults(t: &TruckSim, spec: &SynthSpec, truth: &mut Truth) -> Result<(), SynthError> {
    let f = &t.faults;
    let mut rows = Vec::new();
    if let (Some((strut, ..)), Some((a, b))) = (f.stuck, f.stuck_rows) {
        rows.push(("stuck_strut", haulmon_core::sample::STRUTS[strut], a, b));
    }
    if let Some((a, b)) = f.hidden_rows {
        rows.push(("dropout", "", a, b));
    }
    // A jump that stamped no row (the truck logged nothing after it that day) did nothing; one within a
    // longer stop leaves the times in order, and is listed apart (its day's later times are still 5
    // minutes early in the log).
    match (f.clock_jump_at, f.jump_went_back) {
        (Some(a), Some(true)) => rows.push(("clock_jump_back_5min", "", a, a)),
        (Some(a), Some(false)) => rows.push(("clock_jump_back_5min_unseen", "", a, a)),
        _ => {}
    }
    for (kind, strut, a, b) in rows {
        writeln!(
            truth.faults,
            "{},{kind},{strut},{},{}",
            t.id,
            local_text(spec.start, a),
            local_text(spec.start, b)
        )
        .map_err(|source| SynthError::Io {
            path: "truth/faults.csv".into(),
            source,
        })?;
    }
    Ok(())
}

/// Queue, spot and load: the cycle's payload and load position give the static strut forces.
fn begin_loading(t: &mut TruckSim, site: &Site, config: &Config, now: i64) {
    let p = &site.payload;
    let mean = if t.overloader {
        p.overload_mean_fraction
    } else {
        p.mean_fraction
    };
    t.payload_fraction = (mean + p.sd_fraction * t.rng.normal()).clamp(0.6, 1.35);
    t.phase = Phase::Loading {
        until_ms: now + 180_000 + (t.rng.uniform() * 300_000.0) as i64,
    };
    t.loaded = false;
    t.s_m = 0.0;
    set_static(t, config, 0.0);
}

/// Static strut forces (kN) and effective strut areas for the truck at `payload_fraction` (0 = empty).
fn set_static(t: &mut TruckSim, config: &Config, payload_fraction: f64) {
    let truck = &config.truck_models[&t.model];
    let d = &config.dynamics[&t.model];
    // The full truck stands on a rigid road; the section only matters to the half models.
    let road = config
        .road_sections
        .values()
        .next()
        .expect("validated: at least the seed section");
    let load = Loading {
        payload_fraction,
        cg_forward_m: 0.0,
        cg_left_m: if payload_fraction > 0.0 {
            t.cg_left_m
        } else {
            0.0
        },
    };
    let m = build(TruckKind::Full, truck, d, road, &load);
    let zero = vec![0.0; m.inputs.len()];
    let z = m
        .static_state(&zero)
        .expect("positive definite with tires on the road");
    let zs: Vec<f64> = z.iter().copied().collect();
    let v = vec![0.0; m.n()];
    let mut k = 0;
    for e in &m.elements {
        if let haulmon_models::mbd::Role::Strut(i) = e.role {
            t.static_kn[i] = m.element_force(e, &zs, &v, &zero, &zero) / 1000.0;
            t.areas_m2[i] = m.strut_areas_m2[i];
            k += 1;
        }
    }
    debug_assert_eq!(k, 4);
}

/// Write one sample at `now` (unless a dropout hides it); returns the speed used, km/h.
#[allow(clippy::too_many_arguments)]
fn emit_sample(
    t: &mut TruckSim,
    route: &Route,
    segments: &[Segment],
    site: &Site,
    spec: &SynthSpec,
    libs: &HashMap<String, Rc<Response>>,
    now: i64,
    truth: &mut Truth,
    report: &mut SynthReport,
    out: &Path,
    files: &mut Vec<PathBuf>,
    writer: &mut LogWriter,
) -> Result<f64, SynthError> {
    let sp = &site.speed;
    let (mut pos, route_grade) = route.at(t.s_m);
    if site.gps_noise_m > 0.0 {
        for k in 0..2 {
            t.gps_offset[k] = 0.9 * t.gps_offset[k]
                + (1.0f64 - 0.81).sqrt() * site.gps_noise_m * t.gps_rng.normal();
            pos[k] += t.gps_offset[k];
        }
    }
    let grade = if t.loaded { route_grade } else { -route_grade };
    let mut kmh = if t.loaded {
        if grade > 0.0 {
            sp.loaded_kmh - sp.grade_slowdown_kmh * grade * 100.0
        } else {
            sp.loaded_kmh.min(
                sp.loaded_descent_kmh
                    .max(sp.loaded_kmh + grade * 100.0 * sp.grade_slowdown_kmh),
            )
        }
    } else if grade > 0.0 {
        sp.empty_kmh - 0.4 * sp.grade_slowdown_kmh * grade * 100.0
    } else {
        sp.empty_kmh
    };
    // Near the loading point and the dump trucks accelerate and brake.
    let from_end = t.s_m.min(route.length_m() - t.s_m);
    kmh *= (0.35 + from_end / 150.0).min(1.0);
    t.speed_noise = 0.95 * t.speed_noise + 0.31 * t.rng.normal();
    let kmh = (kmh + sp.sd_kmh * t.speed_noise).clamp(5.0, 60.0);
    let seg = route.segment_at(t.s_m.clamp(0.0, route.length_m()));
    let scale = (segments[seg].g_n0 / response::reference_g()).sqrt();
    let lib = &libs[&t.model];
    let fraction = if t.loaded { t.payload_fraction } else { 0.0 };
    let dynamic = lib.at(t.odometer_m, kmh, t.loaded, fraction, scale);
    let mut kpa = [0.0; 4];
    for k in 0..4 {
        kpa[k] = ((t.static_kn[k] + dynamic[k]) / t.areas_m2[k]).max(50.0);
    }
    // A warp: its diagonal force change, empty and loaded, under the sensor faults.
    if let Some(w) = t.warp.filter(|w| now >= w.from_ms) {
        let df = w.force_kn(&t.areas_m2);
        for k in 0..4 {
            kpa[k] = ((t.static_kn[k] + dynamic[k] + WARP_SIGN[k] * df) / t.areas_m2[k]).max(50.0);
        }
    }
    // Sensor faults.
    if let Some((strut, a, b)) = t.faults.stuck {
        if now >= a && now < b {
            let v = *t.faults.stuck_value.get_or_insert(kpa[strut]);
            kpa[strut] = v;
            take_row(&mut t.faults.stuck_rows, now);
        }
    }
    let mut spike = None;
    if t.rng.uniform() < site.faults.spike_per_sample {
        let strut = (t.rng.next_u64() % 4) as usize;
        kpa[strut] += 15_000.0;
        spike = Some(strut);
    }
    if let Some((a, b)) = t.faults.dropout {
        if now >= a && now < b {
            report.dropped_rows += 1;
            take_row(&mut t.faults.hidden_rows, now);
            return Ok(kmh);
        }
    }
    // A spike in a row the log has (one a dropout hides is no fault of the log), at the true time.
    if let Some(strut) = spike {
        let at = local_text(spec.start, now);
        writeln!(
            truth.faults,
            "{},spike,{},{at},{at}",
            t.id,
            haulmon_core::sample::STRUTS[strut]
        )
        .map_err(|source| SynthError::Io {
            path: "truth/faults.csv".into(),
            source,
        })?;
    }
    let stamp = match t.faults.clock_jump_at {
        Some(a) if now >= a => {
            let last = t.last_stamp_ms;
            t.faults
                .jump_went_back
                .get_or_insert(last.is_some_and(|l| now - 300_000 < l));
            now - 300_000
        }
        _ => now,
    };
    t.last_stamp_ms = Some(stamp);
    // One file per truck per day (or per truck), as exports come.
    let day = if spec.file_per_day {
        now.div_euclid(86_400_000) as u32
    } else {
        0
    };
    if t.file_day != Some(day) {
        let name = if spec.file_per_day {
            let (y, m, d) = civil_add_days(spec.start, day);
            format!("{}_{y:04}-{m:02}-{d:02}.csv", t.id)
        } else {
            format!("{}.csv", t.id)
        };
        let path = out.join(name);
        writer.open(t.index, path.clone())?;
        files.push(path);
        t.file_day = Some(day);
    }
    let gear = ((kmh / 8.5).ceil() as i32).clamp(1, 6);
    let payload_t = if t.loaded { t.payload_t } else { 0.0 };
    writer.push(Row {
        truck: t.index,
        stamp_ms: stamp,
        service_h: t.service_h,
        loaded: t.loaded,
        kmh,
        gear,
        values: [
            payload_t, kpa[0], kpa[1], kpa[2], kpa[3], pos[0], pos[1], pos[2],
        ],
    })?;
    report.rows += 1;
    Ok(kmh)
}
