//! A mine-grid site with a `[projection]` (#36): replay's GeoJSON of the segments is RFC 7946 WGS84 and
//! `segments.grid.geojson` beside it keeps the grid, naming it; both validate with PyPI `geojson`, and
//! every vertex of the WGS84 file lands within 0.1 m of the grid file's when taken back to the grid by
//! PROJ (pyproj) independently (tests/python/check_projection.py). A site with both a geodetic origin and
//! a projection, or a projection out of bounds, is refused naming `[projection]`.

use std::path::Path;

use serde_json::Value;

use crate::common::{haulmon, python_module, replay_to, sample_logs};

/// The grid point's position and the grid's rotation and scale (a grid turned 1.25° from true north at a
/// combined scale factor of 0.99985, as a surveyed pit grid might be).
const PROJECTION: (f64, f64, f64, f64, f64, f64) = (-23.36, 119.73, 1000.0, 500.0, 1.25, 0.99985);

fn site_with(dir: &Path, extra: &str) -> std::path::PathBuf {
    let builtin = include_str!("../../config/site.toml");
    let path = dir.join("site.toml");
    std::fs::write(&path, format!("{builtin}\n{extra}")).unwrap();
    path
}

fn projection_table() -> String {
    let (lat, lon, e, n, rot, k) = PROJECTION;
    format!(
        "[projection]\nlat_deg = {lat:?}\nlon_deg = {lon:?}\neast_m = {e:?}\nnorth_m = {n:?}\n\
         rotation_deg = {rot:?}\nscale = {k:?}\nname = \"Test pit grid\"\n"
    )
}

#[test]
fn a_projected_mine_grid_writes_wgs84_geojson_that_proj_takes_back_to_the_grid() {
    let dir = tempfile::tempdir().unwrap();
    let site = site_with(dir.path(), &projection_table());
    let config = dir.path().join("c.toml");
    std::fs::write(
        &config,
        format!("[segments]\nsite = {:?}\n", site.display().to_string()),
    )
    .unwrap();
    let (out, db) = (dir.path().join("out"), dir.path().join("orders.sqlite"));
    replay_to(&sample_logs(".csv"), &config, &out, Some(&db));
    let read = |name: &str| -> Value {
        serde_json::from_str(&std::fs::read_to_string(out.join(name)).unwrap()).unwrap()
    };
    let (wgs84, grid) = (read("segments.geojson"), read("segments.grid.geojson"));
    crate::common::assert_only_replay_outputs(&out);
    assert_eq!(wgs84["coordinate_units"], "deg");
    assert_eq!(grid["coordinate_units"], "m");
    assert_eq!(grid["grid_crs"]["name"], "Test pit grid");
    assert!(wgs84.get("crs").is_none() && wgs84.get("grid_crs").is_none());
    // The grid file is the segments' own definition: the first segment starts at the first route point.
    assert_eq!(
        grid["features"][0]["geometry"]["coordinates"][0],
        serde_json::json!([1000.0, 500.0])
    );
    // That point is the grid point itself: its latitude and longitude are the projection's.
    let first = &wgs84["features"][0]["geometry"]["coordinates"][0];
    assert!(
        (first[0].as_f64().unwrap() - PROJECTION.1).abs() < 1e-8,
        "{first}"
    );
    assert!(
        (first[1].as_f64().unwrap() - PROJECTION.0).abs() < 1e-8,
        "{first}"
    );

    dashboard_draws_it_to_scale(&out, &db, &grid);

    if !python_module(
        "pyproj",
        "HAULMON_REQUIRE_PY_PROJ",
        "pip install pyproj geojson",
    ) || !python_module("geojson", "HAULMON_REQUIRE_PY_PROJ", "pip install geojson")
    {
        return;
    }
    let (lat, lon, e, n, rot, k) = PROJECTION;
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/python/check_projection.py");
    let o = std::process::Command::new("python3")
        .arg(&script)
        .arg(out.join("segments.geojson"))
        .arg(out.join("segments.grid.geojson"))
        .args([lat, lon, e, n, rot, k].map(|v| format!("{v:?}")))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["problems"], serde_json::json!([]), "{report}");
    assert!(report["vertices"].as_u64().unwrap() >= 200, "{report}");
    let worst = report["max_error_m"].as_f64().unwrap();
    assert!(worst < 0.1, "{report}");
    eprintln!("projection: {report}");
}

#[test]
fn a_projection_beside_a_geodetic_origin_or_out_of_bounds_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    for (extra, says) in [
        (
            format!(
                "[geodetic_origin]\nlat_deg = -23.36\nlon_deg = 119.73\n\n{}",
                projection_table()
            ),
            "`[projection]` is for mine-grid positions",
        ),
        (
            projection_table().replace("scale = 0.99985", "scale = 2.0"),
            "[projection]: `scale`",
        ),
        (
            projection_table().replace("lat_deg = -23.36", "lat_deg = 91.0"),
            "[projection]: `lat_deg`",
        ),
        (
            projection_table().replace("rotation_deg = 1.25", "rotation_deg = nan"),
            "[projection]: `rotation_deg`",
        ),
        (
            projection_table().replace("name = \"Test pit grid\"", "name = \"\""),
            "[projection]: `name`",
        ),
        (
            format!("{}zone = 50\n", projection_table()),
            "unknown field `zone`",
        ),
        // UTM coordinates given for the grid point of a local grid (found from outside: the WGS84 file
        // then had latitudes of -401°).
        (
            projection_table()
                .replace("east_m = 1000.0", "east_m = 500000.0")
                .replace("north_m = 500.0", "north_m = 7400000.0"),
            "km from the grid point (500000, 7400000); a mine grid's points lie within 100 km of it",
        ),
        (
            projection_table().replace("Test pit grid", "Test\u{2028}grid"),
            "[projection]: `name`",
        ),
    ] {
        let site = site_with(dir.path(), &extra);
        let config = dir.path().join("c.toml");
        std::fs::write(
            &config,
            format!("[segments]\nsite = {:?}\n", site.display().to_string()),
        )
        .unwrap();
        let logs = sample_logs(".csv");
        let mut args = vec!["replay"];
        args.extend(logs.iter().map(|s| s.as_str()));
        let out = dir.path().join("never");
        args.extend([
            "--config",
            config.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let o = haulmon(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{extra}");
        assert!(err.contains(says), "{extra}: {err}");
        assert!(err.contains("site.toml"), "names the file: {err}");
    }
}

/// The dashboard on the WGS84 file draws each segment as long as it is on the ground (its grid length
/// over the grid's scale) within 0.5 %: degrees of longitude are not taken for degrees of latitude.
fn dashboard_draws_it_to_scale(out: &Path, db: &Path, grid: &Value) {
    if !crate::serve::browser_available() {
        return;
    }
    let (_server, addr) = crate::serve::serve(out, db, &[]);
    let browser = crate::serve::Browser::start();
    browser.go(&format!("http://{addr}/"));
    let features = grid["features"].as_array().unwrap();
    crate::serve::wait_for("the map", || {
        browser.run("return document.querySelectorAll('#map line').length")
            == serde_json::json!(features.len())
    });
    let drawn = browser.run(
        "return [...document.querySelectorAll('#map line')].map((l) => [Number(l.dataset.segment),
           Math.hypot(l.x2.baseVal.value - l.x1.baseVal.value, l.y2.baseVal.value - l.y1.baseVal.value)])",
    );
    for d in drawn.as_array().unwrap() {
        let seg = d[0].as_i64().unwrap();
        let f = features
            .iter()
            .find(|f| f["properties"]["segment"] == seg)
            .unwrap();
        let c = &f["geometry"]["coordinates"];
        let p = |i: usize, k: usize| c[i][k].as_f64().unwrap();
        let ground = (p(1, 0) - p(0, 0)).hypot(p(1, 1) - p(0, 1)) / PROJECTION.5;
        let shown = d[1].as_f64().unwrap();
        assert!(
            (shown / ground - 1.0).abs() < 0.005,
            "segment {seg}: drawn {shown} m, {ground} m on the ground"
        );
    }
    assert_eq!(
        browser.run("return document.getElementById('north').title"),
        serde_json::json!("true north")
    );
}

/// `haulmon site learn` on a network file with a `[projection]`: the file keeps it, `--geojson` is WGS84
/// and its `.grid.geojson` twin is on the grid, the same network.
#[test]
fn a_learned_network_keeps_its_projection_and_writes_both_files() {
    let dir = tempfile::tempdir().unwrap();
    let (site, geo) = (dir.path().join("net.toml"), dir.path().join("net.geojson"));
    let logs = Path::new(env!("CARGO_MANIFEST_DIR")).join("replay-data");
    let learn = || {
        let o = haulmon(&[
            "site",
            "learn",
            logs.to_str().unwrap(),
            "--out",
            site.to_str().unwrap(),
            "--geojson",
            geo.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    learn();
    assert!(!dir.path().join("net.grid.geojson").exists());
    let text = std::fs::read_to_string(&site).unwrap();
    std::fs::write(&site, format!("{text}\n{}", projection_table())).unwrap();
    learn();
    assert!(std::fs::read_to_string(&site)
        .unwrap()
        .contains("name = \"Test pit grid\""));
    let read =
        |p: &Path| -> Value { serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap() };
    let (wgs84, grid) = (read(&geo), read(&dir.path().join("net.grid.geojson")));
    assert_eq!(wgs84["coordinate_units"], "deg");
    assert_eq!(grid["grid_crs"]["name"], "Test pit grid");
    let n = wgs84["features"].as_array().unwrap().len();
    assert!(n >= 2 && grid["features"].as_array().unwrap().len() == n);
    let lon = wgs84["features"][0]["geometry"]["coordinates"][0][0]
        .as_f64()
        .unwrap();
    assert!((lon - PROJECTION.1).abs() < 0.1, "{lon}");
}
