//! A statistical VIMS log generator for the shipped sample data and for benchmarks (`haulmon gen-log`).
//!
//! It is not physics-based: strut pressures are static levels per load state plus correlated road noise,
//! occasional bumps and, for chosen trucks, a persistent off-centre load. It exists so that replay has
//! realistic-looking input of any size; `haulmon synth` (multibody-driven) is planned to replace it for
//! analysis work. Output follows replay-data/SCHEMA.md with the default column names and units (kPa, km/h,
//! tonnes, local time in the configured zone). Deterministic: the same spec gives the same bytes.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use haulmon_core::site::{Route, RouteSpec};
use haulmon_models::rng::Rng;

#[derive(Debug, Clone)]
pub struct GenSpec {
    pub trucks: Vec<GenTruck>,
    /// Trucks (by index) that load persistently off-centre (heavy right rear).
    pub imbalanced: Vec<usize>,
    pub site: String,
    /// Local start time, `YYYY-MM-DD HH:MM:SS`; the day part advances per file.
    pub start_date: (i32, u32, u32),
    pub days: u32,
    /// Operating hours per day (from 06:00 local).
    pub hours_per_day: f64,
    pub seed: u64,
    /// Share of rows written malformed on purpose (exercise rejection); 0 for clean data.
    pub bad_row_rate: f64,
    /// One file per truck per day when true, else one file per truck.
    pub file_per_day: bool,
}

#[derive(Debug, Clone)]
pub struct GenTruck {
    pub id: String,
    pub rated_payload_t: f64,
    /// Service meter at the start, hours; each truck starts within 2,000 h above it.
    pub service_hours_h: f64,
}

/// When the generated trucks run.
#[derive(Debug, Clone, Copy)]
pub struct Schedule {
    /// First day (local).
    pub start: (i32, u32, u32),
    pub days: u32,
    /// Operating hours per day, from 06:00 local.
    pub hours_per_day: f64,
}

/// A generator spec that cannot be met (the message names the option).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct GenSpecError(pub String);

impl GenSpec {
    /// A spec for trucks of the configured fleet, checked: ids must be in the fleet, the rates sensible.
    pub fn for_fleet(
        config: &haulmon_core::config::Config,
        ids: &[String],
        imbalanced: &[String],
        schedule: Schedule,
        seed: u64,
        bad_row_rate: f64,
        file_per_day: bool,
    ) -> Result<GenSpec, GenSpecError> {
        if ids.is_empty() {
            return Err(GenSpecError("no trucks to generate".into()));
        }
        if !(0.0..1.0).contains(&bad_row_rate) {
            return Err(GenSpecError("the bad-row rate must be in [0, 1)".into()));
        }
        if !(schedule.hours_per_day > 0.0 && schedule.hours_per_day <= 24.0) {
            return Err(GenSpecError("hours per day must be in (0, 24]".into()));
        }
        let mut trucks = Vec::new();
        for id in ids {
            let model = config
                .fleet
                .get(id)
                .ok_or_else(|| GenSpecError(format!("`{id}` is not in the configured fleet")))?;
            // Start the service meter near the seed fleet's mean for the model (the loaded predictor's
            // centring constant), so the embedded MLR predictors are used inside their range.
            let service_hours_h = config
                .mlr
                .predictors
                .iter()
                .find(|p| &p.truck_model == model && p.load_state == "loaded")
                .and_then(|p| p.centres.sh)
                .map_or(8_000.0, |c| (c - 1_000.0).max(0.0));
            trucks.push(GenTruck {
                id: id.clone(),
                rated_payload_t: config.truck_models[model].rated_payload_t,
                service_hours_h,
            });
        }
        let imbalanced = imbalanced
            .iter()
            .map(|id| {
                ids.iter().position(|x| x == id).ok_or_else(|| {
                    GenSpecError(format!(
                        "imbalanced truck `{id}` is not among the generated trucks"
                    ))
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(GenSpec {
            trucks,
            imbalanced,
            site: config.site_id.clone(),
            start_date: schedule.start,
            days: schedule.days,
            hours_per_day: schedule.hours_per_day,
            seed,
            bad_row_rate,
            file_per_day,
        })
    }
}

/// Header line of generated logs (the default column names).
pub const HEADER: &str = "site_code,local_time,equipment_id,service_hours,payload_status,ground_speed,gear,payload,lf_strut,rf_strut,lr_strut,rr_strut,x_m,y_m,z_m";

/// Distance between VIMS samples: 30 ft.
const SAMPLE_SPACING_M: f64 = 9.144;

/// The generator's haul route: a pit ramp and a surface road, 4.2 km one way, 80 m of descent into the pit.
fn route() -> Route {
    let spec = RouteSpec {
        name: "gen-log".into(),
        section: None,
        points: vec![
            [1000.0, 500.0, 1520.0],
            [1600.0, 520.0, 1540.0],
            [2100.0, 900.0, 1570.0],
            [2600.0, 1500.0, 1600.0],
            [3300.0, 1650.0, 1600.0],
            [4000.0, 1700.0, 1600.0],
        ],
        open_day: None,
        close_day: None,
    };
    Route::new(&spec, "", 50.0, 0)
}

/// Write the logs for `spec` into `dir`; returns the files written and the number of data rows.
pub fn generate(spec: &GenSpec, dir: &Path) -> std::io::Result<(Vec<PathBuf>, u64)> {
    std::fs::create_dir_all(dir)?;
    let route = route();
    let mut files = Vec::new();
    let mut rows = 0;
    for (ti, gt) in spec.trucks.iter().enumerate() {
        let (truck, rated) = (&gt.id, &gt.rated_payload_t);
        let mut rng = Rng::new(spec.seed.wrapping_mul(1_000_003).wrapping_add(ti as u64));
        let mut service_h = gt.service_hours_h + 2_000.0 * rng.uniform();
        let imbalanced = spec.imbalanced.contains(&ti);
        let mut out: Option<BufWriter<File>> = None;
        for day in 0..spec.days {
            if out.is_none() || spec.file_per_day {
                if let Some(mut o) = out.take() {
                    o.flush()?;
                }
                let name = if spec.file_per_day {
                    let (y, m, d) = civil_add_days(spec.start_date, day);
                    format!("{truck}_{y:04}-{m:02}-{d:02}.csv")
                } else {
                    format!("{truck}.csv")
                };
                let path = dir.join(name);
                let mut w = BufWriter::with_capacity(1 << 20, File::create(&path)?);
                writeln!(w, "{HEADER}")?;
                files.push(path);
                out = Some(w);
            }
            let w = out.as_mut().expect("opened above");
            // Seconds since local midnight of the first day; a shift may run past midnight.
            // Stagger truck start times so trucks are not in lockstep.
            let day0 = day as f64 * 86_400.0;
            let mut t_s = day0 + 6.0 * 3600.0 + 97.0 * ti as f64;
            let end_s = day0 + 6.0 * 3600.0 + spec.hours_per_day * 3600.0;
            let mut noise = [0.0f64; 4];
            while t_s < end_s {
                // One haul cycle: loaded travel out, empty travel back, then loading time. Payloads
                // scatter 6 % around 97 % of rated, so most months meet 10/10/20 and some loads do not.
                let payload =
                    (rated * (0.97 + 0.06 * rng.normal())).clamp(0.6 * rated, 1.35 * rated);
                for loaded in [true, false] {
                    let mut s = 0.0;
                    while s < route.length_m() && t_s < end_s {
                        let grade_slow = if loaded { 0.8 } else { 1.0 };
                        let speed_kmh = (grade_slow * (38.0 + 8.0 * rng.normal())).clamp(8.0, 60.0);
                        let gear = ((speed_kmh / 9.0).ceil() as i32).clamp(1, 6);
                        let (static_front, static_rear) = if loaded {
                            (7600.0, 8300.0)
                        } else {
                            (2700.0, 2450.0)
                        };
                        let amplitude = if loaded { 1100.0 } else { 350.0 };
                        // AR(1) road noise per strut, correlated along the road.
                        for n in noise.iter_mut() {
                            *n = 0.85 * *n + 0.53 * rng.normal();
                        }
                        let bump = if rng.uniform() < 0.004 {
                            4500.0 * (0.6 + rng.uniform())
                        } else {
                            0.0
                        };
                        let bump_strut = (rng.next_u64() % 4) as usize;
                        let mut p = [
                            static_front + amplitude * noise[0],
                            static_front + amplitude * noise[1],
                            static_rear + amplitude * noise[2],
                            static_rear + amplitude * noise[3],
                        ];
                        p[bump_strut] += bump;
                        // Diagonal twist on rough patches: rack.
                        let twist = if loaded {
                            2400.0 * noise[0] * noise[3].signum()
                        } else {
                            0.0
                        };
                        p[0] += twist * 0.5;
                        p[3] += twist * 0.5;
                        if loaded && imbalanced {
                            p[3] += 5200.0;
                            p[2] -= 1500.0;
                        }
                        for v in p.iter_mut() {
                            *v = v.max(150.0);
                        }
                        let ([x, y, z], _) = if loaded {
                            route.at(s)
                        } else {
                            route.at(route.length_m() - s)
                        };
                        let secs = t_s.floor() as i64;
                        let millis = ((t_s - secs as f64) * 1000.0).floor() as i64;
                        let date = civil_add_days(spec.start_date, (secs / 86_400) as u32);
                        let secs = secs % 86_400;
                        let (hh, mm, ss) = (secs / 3600, (secs / 60) % 60, secs % 60);
                        let status = if loaded { "Loaded" } else { "Empty" };
                        let pl = if loaded { payload } else { 0.0 };
                        if spec.bad_row_rate > 0.0 && rng.uniform() < spec.bad_row_rate {
                            // A corrupted export row: cut-off line or garbage in a pressure field.
                            if rng.uniform() < 0.5 {
                                writeln!(w, "{},{:04}-{:02}-{:02} {hh:02}:{mm:02}:{ss:02}.{millis:03},{truck},{service_h:.1}", spec.site, date.0, date.1, date.2)?;
                            } else {
                                writeln!(w, "{},{:04}-{:02}-{:02} {hh:02}:{mm:02}:{ss:02}.{millis:03},{truck},{service_h:.1},{status},{speed_kmh:.1},{gear},{pl:.1},#VALUE!,{:.1},{:.1},{:.1},{x:.1},{y:.1},{z:.1}", spec.site, date.0, date.1, date.2, p[1], p[2], p[3])?;
                            }
                        } else {
                            writeln!(
                                w,
                                "{},{:04}-{:02}-{:02} {hh:02}:{mm:02}:{ss:02}.{millis:03},{truck},{service_h:.1},{status},{speed_kmh:.1},{gear},{pl:.1},{:.1},{:.1},{:.1},{:.1},{x:.1},{y:.1},{z:.1}",
                                spec.site, date.0, date.1, date.2, p[0], p[1], p[2], p[3]
                            )?;
                        }
                        rows += 1;
                        let dt = SAMPLE_SPACING_M / (speed_kmh / 3.6);
                        t_s += dt;
                        service_h += dt / 3600.0;
                        s += SAMPLE_SPACING_M;
                    }
                }
                // Queue, spot, load and dump: 4 to 10 minutes without travel samples.
                let idle = 240.0 + 360.0 * rng.uniform();
                t_s += idle;
                service_h += idle / 3600.0;
            }
            // The service meter runs overnight for shift changes and maintenance checks too.
            service_h += 2.0;
        }
        if let Some(mut o) = out.take() {
            o.flush()?;
        }
    }
    Ok((files, rows))
}

pub fn civil_add_days((y, m, d): (i32, u32, u32), add: u32) -> (i32, u32, u32) {
    let days = haulmon_core::time::days_from_civil(y as i64, m as i64, d as i64) + add as i64;
    let (year, month, day) = haulmon_core::time::civil_from_days(days);
    (year as i32, month as u32, day as u32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn civil_add_days_crosses_months_and_leap_years() {
        assert_eq!(civil_add_days((2019, 7, 31), 1), (2019, 8, 1));
        assert_eq!(civil_add_days((2020, 2, 28), 1), (2020, 2, 29));
        assert_eq!(civil_add_days((2019, 12, 31), 1), (2020, 1, 1));
        assert_eq!(civil_add_days((2019, 7, 1), 0), (2019, 7, 1));
    }

    #[test]
    fn same_spec_same_bytes() {
        let spec = GenSpec {
            trucks: vec![GenTruck {
                id: "HT101".into(),
                rated_payload_t: 218.0,
                service_hours_h: 10_000.0,
            }],
            imbalanced: vec![],
            site: "KUC".into(),
            start_date: (2019, 7, 1),
            days: 1,
            hours_per_day: 0.5,
            seed: 7,
            bad_row_rate: 0.01,
            file_per_day: true,
        };
        let a = tempfile::tempdir().unwrap();
        let b = tempfile::tempdir().unwrap();
        let (fa, na) = generate(&spec, a.path()).unwrap();
        let (fb, nb) = generate(&spec, b.path()).unwrap();
        assert_eq!(na, nb);
        assert!(na > 100);
        assert_eq!(
            std::fs::read(&fa[0]).unwrap(),
            std::fs::read(&fb[0]).unwrap()
        );
    }
}
