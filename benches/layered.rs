//! Layered elastic point-response cost: preparing the k quadrature and solutions for the seed's four-layer
//! section, then responses at points under a dual set. Baseline in the same run: one Boussinesq closed-form
//! evaluation (the cheapest possible answer, homogeneous only).

use std::time::Instant;

use haulmon_core::config::Config;
use haulmon_models::layered::{Bottom, CircularLoad, Solver};

fn main() {
    let c = Config::default();
    let system = haulmon_models::pavement::layered_system(
        &c.road_sections["seed"].layers,
        Bottom::HalfSpace,
    );
    let a = 0.631;
    let reps = 20;
    let t = Instant::now();
    let mut solver = None;
    for _ in 0..reps {
        solver = Some(Solver::new(system.clone(), a, 2.6, 1e-3).unwrap());
    }
    let prep = t.elapsed().as_secs_f64() / reps as f64;
    let solver = solver.unwrap();
    let loads = [
        CircularLoad {
            x_m: 0.0,
            y_m: 0.0,
            pressure_kpa: 820.0,
            radius_m: a,
        },
        CircularLoad {
            x_m: 1.6,
            y_m: 0.0,
            pressure_kpa: 820.0,
            radius_m: a,
        },
    ];
    let n = 2000;
    let t = Instant::now();
    let mut acc = 0.0;
    for i in 0..n {
        // Points at the base top and deeper (the road model's strain checks), under and between the tires.
        let r = solver.response(
            &loads,
            0.8 * (i % 3) as f64,
            0.1 * (i % 5) as f64,
            0.5 + 0.5 * (i % 7) as f64,
        );
        acc += r.ezz;
    }
    let point = t.elapsed().as_secs_f64() / n as f64;
    let t = Instant::now();
    let mut b = 0.0;
    for i in 0..1_000_000 {
        let z = 0.5 + 1e-7 * i as f64;
        let s = (a * a + z * z).sqrt();
        b += 820.0 * (1.0 - z.powi(3) / s.powi(3));
    }
    let bous = t.elapsed().as_secs_f64() / 1e6;
    std::hint::black_box((acc, b));
    println!("seed section, 4 layers on a half-space, contact radius {a} m, dual set 1.6 m");
    println!(
        "prepare (k quadrature and one layer solve per node)  {:>8.3} ms",
        prep * 1e3
    );
    println!("point response, two wheels, z 0.5-3.5 m             {:>8.1} µs  ({:.0} x a Boussinesq closed form)", point * 1e6, point / bous);
}
