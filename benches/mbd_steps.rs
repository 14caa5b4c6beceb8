//! Newmark steps per second of each multibody model on one core, and the time to simulate 1 km of class D
//! road at 57 km/h (road generation included). Baseline in the same run: the bare arithmetic of one step
//! of an n-DOF folded Newmark map (three n x n matrix-vector products), timed on the same machine.

use std::time::Instant;

use haulmon_core::config::Config;
use haulmon_models::mbd::trucks::{build, run, Loading, RunSpec, TruckKind};
use haulmon_models::road_profile::{generate, ProfileSpec, RoadClass};

fn bare_matvec_steps_per_s(n: usize) -> f64 {
    let a: Vec<f64> = (0..n * n).map(|i| (i % 7) as f64 * 1e-3).collect();
    let mut x: Vec<f64> = (0..n).map(|i| i as f64).collect();
    let mut y = vec![0.0; n];
    let steps = 2_000_000 / n.max(1);
    let t = Instant::now();
    for _ in 0..steps {
        for rep in 0..3 {
            for i in 0..n {
                let row = &a[i * n..(i + 1) * n];
                y[i] = row.iter().zip(&x).map(|(p, q)| p * q).sum::<f64>() + rep as f64;
            }
        }
        std::mem::swap(&mut x, &mut y);
    }
    std::hint::black_box(&x);
    steps as f64 / t.elapsed().as_secs_f64()
}

fn main() {
    let c = Config::default();
    let (t, d, r) = (
        &c.truck_models["797F"],
        &c.dynamics["797F"],
        &c.road_sections["seed"],
    );
    let load = Loading {
        payload_fraction: 1.0,
        cg_forward_m: 0.0,
        cg_left_m: 0.0,
    };
    let speed = 57.0 / 3.6;
    let dt = 5e-4;
    let t0 = Instant::now();
    let tracks = generate(
        &ProfileSpec::iso(RoadClass::D, d.rear_track_m),
        1000.0 + d.wheelbase_m + 1.0,
        0.05,
        1,
    );
    let t_road = t0.elapsed().as_secs_f64();
    println!(
        "road: 1 km class D, 2000 harmonics, 0.05 m grid, generated in {:.2} s",
        t_road
    );
    // The half model's run doubles as the end-to-end figure with the road generation.
    let mut half_secs = 0.0;
    for (name, kind) in [
        ("half (18 DOF)", TruckKind::Half),
        (
            "dual (14 DOF)",
            TruckKind::Dual {
                alpha: 1.0,
                beta: 1.0,
            },
        ),
        ("full (8 DOF)", TruckKind::Full),
    ] {
        let model = build(kind, t, d, r, &load);
        let n = model.n();
        let start = Instant::now();
        let res = run(
            &model,
            &tracks,
            &RunSpec {
                speed_mps: speed,
                dt_s: dt,
                record_every: 0,
                stats: true,
            },
        );
        let secs = start.elapsed().as_secs_f64();
        if kind == TruckKind::Half {
            half_secs = secs;
        }
        let rate = res.steps as f64 / secs;
        let bare = bare_matvec_steps_per_s(n);
        println!(
            "{name:<14} {:>9.0} steps/s with outputs ({:.2} s for 1 km at 57 km/h, {} steps, {} contact changes); bare {n}-DOF step arithmetic {:>9.0}/s, ratio {:.2}",
            rate, secs, res.steps, res.contact_changes, bare, rate / bare
        );
    }
    println!(
        "1 km end to end (road + half model): {:.2} s",
        t_road + half_secs
    );
}
