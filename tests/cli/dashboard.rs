//! The dashboard's grader view in headless Chromium (#36): the grading queue by priority with the
//! travel order and distances from the grader, each order on the map, the segment card, the map's
//! legend, scale bar and north arrow, road incidents on the map and the maintenance list, the fleet
//! table sortable by any column, touch-sized
//! buttons, the queue above the fold at 1024 × 768, no console errors, no request off loopback, and
//! screenshots of the view at 1500 × 1000 and 1024 × 768 in the test's output folder.

use std::path::{Path, PathBuf};

use serde_json::{json, Value};

use crate::common::haulmon;
use crate::serve::{
    browser_available, http, order_state, prepared, serve, wait_for, Browser, Killed,
};

/// Where the screenshots go: `target/tmp/dashboard/` (Cargo's folder for integration tests' files).
fn shots_dir() -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("dashboard");
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn get(addr: &str, path: &str) -> Value {
    let (status, body) = http(addr, "GET", path, &[], None);
    assert_eq!(status, 200, "{path}: {body}");
    serde_json::from_str(&body).unwrap()
}

/// Standard base64 (RFC 4648, with padding), as WebDriver sends screenshots.
fn base64_decode(s: &str) -> Vec<u8> {
    let value = |c: u8| -> u32 {
        match c {
            b'A'..=b'Z' => (c - b'A') as u32,
            b'a'..=b'z' => (c - b'a' + 26) as u32,
            b'0'..=b'9' => (c - b'0' + 52) as u32,
            b'+' => 62,
            b'/' => 63,
            _ => panic!("not base64: {c}"),
        }
    };
    let bytes: Vec<u8> = s.bytes().filter(|&c| c != b'=').collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let mut n = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            n |= value(c) << (18 - 6 * i);
        }
        let take = chunk.len() - 1;
        out.extend_from_slice(&n.to_be_bytes()[1..1 + take]);
    }
    out
}

impl Browser {
    /// The page's viewport, `width` × `height` CSS pixels at one device pixel each (Chrome's device
    /// emulation through chromedriver: a window's size would include what headless Chrome keeps of its
    /// frame).
    fn viewport(&self, width: u32, height: u32) {
        self.call(
            "POST",
            "/goog/cdp/execute",
            json!({"cmd": "Emulation.setDeviceMetricsOverride", "params": {
                "width": width, "height": height, "deviceScaleFactor": 1, "mobile": false}}),
        );
    }

    /// A PNG of the viewport, written to `path`.
    fn screenshot(&self, path: &Path) {
        let b64 = self.call("GET", "/screenshot", json!({}));
        let png = base64_decode(b64.as_str().unwrap());
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "a PNG");
        std::fs::write(path, png).unwrap();
    }

    /// Click the element `css` finds (WebDriver's click: scrolled into view, at its centre); again
    /// when a live update replaced the element between the find and the click.
    fn click(&self, css: &str) {
        for _ in 0..10 {
            let found = self.call(
                "POST",
                "/element",
                json!({"using": "css selector", "value": css}),
            );
            let element = found.as_object().unwrap().values().next().unwrap();
            let element = element.as_str().unwrap().to_string();
            let (status, _) = http(
                &format!("127.0.0.1:{}", self.port),
                "POST",
                &format!("/session/{}/element/{element}/click", self.sid),
                &[],
                Some("{}"),
            );
            if status == 200 {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(200));
        }
        panic!("could not click {css}");
    }

    /// The console's messages at level SEVERE since the last call (errors, failed loads).
    fn console_errors(&self) -> Vec<String> {
        self.call("POST", "/se/log", json!({"type": "browser"}))
            .as_array()
            .unwrap()
            .iter()
            .filter(|m| m["level"] == "SEVERE")
            .map(|m| m["message"].as_str().unwrap_or("").to_string())
            .collect()
    }
}

/// The middle of each segment of a segments.geojson, by segment number.
fn midpoints(geo: &Value) -> std::collections::HashMap<i64, [f64; 2]> {
    geo["features"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let c = &f["geometry"]["coordinates"];
            let p = |i: usize, k: usize| c[i][k].as_f64().unwrap();
            (
                f["properties"]["segment"].as_i64().unwrap(),
                [(p(0, 0) + p(1, 0)) / 2.0, (p(0, 1) + p(1, 1)) / 2.0],
            )
        })
        .collect()
}

/// A distance as the queue shows it ("412 m", "1.27 km"), in metres.
fn shown_metres(s: &str) -> f64 {
    if let Some(km) = s.strip_suffix(" km") {
        km.parse::<f64>().unwrap() * 1000.0
    } else {
        s.strip_suffix(" m")
            .unwrap_or_else(|| panic!("a distance: {s:?}"))
            .parse()
            .unwrap()
    }
}

#[test]
fn the_grader_view_on_the_sample() {
    if !browser_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (_server, addr) = serve(&out, &db, &[]);
    drive_grader_view(&addr, "replay");
}

/// The grader view's checks on the feed at `addr` (`haulmon serve` or the daemon's), screenshots named
/// `grader-{name}-WxH.png`.
pub(crate) fn drive_grader_view(addr: &str, name: &str) {
    let addr = addr.to_string();
    let geo = get(&addr, "/api/segments.geojson");
    assert_eq!(geo["coordinate_units"], "m", "the sample is on a mine grid");
    let mids = midpoints(&geo);
    let orders = get(&addr, "/api/orders");
    let mut active: Vec<&Value> = orders
        .as_array()
        .unwrap()
        .iter()
        .filter(|o| o["state"] == "open" || o["state"] == "acknowledged")
        .collect();
    assert!(active.len() >= 3, "the test needs a queue: {orders}");
    active.sort_by(|a, b| {
        let p = |o: &Value| o["priority"].as_f64().unwrap();
        p(b).total_cmp(&p(a))
            .then(a["id"].as_i64().cmp(&b["id"].as_i64()))
    });
    let by_priority: Vec<i64> = active.iter().map(|o| o["id"].as_i64().unwrap()).collect();

    let browser = Browser::start();
    browser.viewport(1500, 1000);
    browser.go(&format!("http://{addr}/"));
    let run = |script: &str| browser.run(script);
    let n_orders = orders.as_array().unwrap().len() as i64;
    wait_for("the grader view to draw", || {
        run("return document.querySelectorAll('#orders tr[data-id]').length") == json!(n_orders)
            && run("return document.getElementById('status').textContent")
                .as_str()
                .unwrap_or("")
                .ends_with("live")
    });

    // The queue: the active orders first, by priority; without a grader position their stops are the
    // priority order and no distance shows.
    let rows = |what: &str| -> Vec<Value> {
        run(&format!(
            "return [...document.querySelectorAll('#orders tr[data-id]')]
               .filter((r) => r.dataset.state === 'open' || r.dataset.state === 'acknowledged')
               .map((r) => {what});"
        ))
        .as_array()
        .unwrap()
        .clone()
    };
    let ids: Vec<i64> = rows("Number(r.dataset.id)")
        .iter()
        .map(|v| v.as_i64().unwrap())
        .collect();
    assert_eq!(ids, by_priority);
    let stops: Vec<String> = rows("r.querySelector('.stop').textContent")
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    let ranks: Vec<String> = (1..=ids.len()).map(|i| i.to_string()).collect();
    assert_eq!(stops, ranks);
    assert!(rows("r.querySelector('.distance').textContent")
        .iter()
        .all(|v| v == "—"));
    // Every active order marked on the map, the next 15 stops with their number; every segment drawn.
    assert_eq!(
        run("return document.querySelectorAll('#map circle[data-order]').length"),
        json!(ids.len())
    );
    assert_eq!(
        run(
            "return [...document.querySelectorAll('#map text[data-order]')]
               .map((t) => Number(t.textContent)).sort((a, b) => a - b)"
        ),
        json!((1..=ids.len().min(15)).collect::<Vec<_>>())
    );
    assert_eq!(
        run("return document.querySelectorAll('#map line').length"),
        json!(mids.len())
    );

    // The grader placed by tapping the map (its middle): the position lands in the map's extent.
    browser.click("#place-grader");
    browser.click("#map");
    let typed = run("return document.getElementById('grader').value");
    let xy: Vec<f64> = typed
        .as_str()
        .unwrap()
        .split(',')
        .map(|v| v.trim().parse().unwrap())
        .collect();
    let (xs, ys): (Vec<f64>, Vec<f64>) = mids.values().map(|p| (p[0], p[1])).unzip();
    let within = |v: f64, all: &[f64]| {
        let (lo, hi) = all
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), &x| (l.min(x), h.max(x)));
        v > lo - 0.2 * (hi - lo) && v < hi + 0.2 * (hi - lo)
    };
    assert!(within(xy[0], &xs) && within(xy[1], &ys), "{typed}");
    assert_eq!(
        run("return document.querySelectorAll('#map circle.grader').length"),
        json!(1)
    );

    // A number beyond a double's range is no position (found from outside: 400 nines read as
    // Infinity and drew Infinity on the map): refused with a message, which a good position clears.
    let set = |text: &str| {
        run(&format!(
            "const g = document.getElementById('grader'); g.value = '{text}';
             g.dispatchEvent(new Event('change'));"
        ));
    };
    let kept = run("return localStorage.getItem('haulmon-grader')");
    set(&format!("{}, 5", "9".repeat(400)));
    let said = run("return document.getElementById('grader-note').textContent");
    assert!(
        said.as_str().unwrap().starts_with("give two numbers"),
        "{said}"
    );
    assert_eq!(run("return localStorage.getItem('haulmon-grader')"), kept);
    set(&format!("{}, {}", xy[0], xy[1]));
    assert_eq!(
        run("return document.getElementById('grader-note').textContent"),
        json!("")
    );

    // A typed position: the stops are the nearest-next tour from it, the distances straight lines.
    let grader = mids[&active.last().unwrap()["segment"].as_i64().unwrap()];
    run(&format!(
        "const g = document.getElementById('grader'); g.value = '{}, {}';
         g.dispatchEvent(new Event('change'));",
        grader[0], grader[1]
    ));
    let at: std::collections::HashMap<i64, [f64; 2]> = active
        .iter()
        .map(|o| {
            (
                o["id"].as_i64().unwrap(),
                mids[&o["segment"].as_i64().unwrap()],
            )
        })
        .collect();
    let dist = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    wait_for("the stops from the grader", || {
        rows("r.querySelector('.distance').textContent")
            .iter()
            .all(|v| v != "—")
    });
    let mut shown: Vec<(i64, usize, f64)> = rows(
        "[Number(r.dataset.id), Number(r.querySelector('.stop').textContent), r.querySelector('.distance').textContent]",
    )
    .iter()
    .map(|v| {
        (
            v[0].as_i64().unwrap(),
            v[1].as_u64().unwrap() as usize,
            shown_metres(v[2].as_str().unwrap()),
        )
    })
    .collect();
    shown.sort_by_key(|r| r.1);
    assert_eq!(
        shown.iter().map(|r| r.1).collect::<Vec<_>>(),
        (1..=active.len()).collect::<Vec<_>>()
    );
    // Each stop the nearest of those left to the one before (ties, adjacent segments either side, to
    // a micrometre), and its distance the straight line from the grader.
    let mut left: Vec<i64> = at.keys().copied().collect();
    let mut here = grader;
    for &(id, stop, metres) in &shown {
        let nearest = left
            .iter()
            .map(|i| dist(here, at[i]))
            .fold(f64::MAX, f64::min);
        assert!(
            dist(here, at[&id]) <= nearest + 1e-6,
            "stop {stop} (order {id}) is not the nearest: {shown:?}"
        );
        left.retain(|&i| i != id);
        here = at[&id];
        let truth = dist(grader, at[&id]);
        let tolerance = if truth < 1000.0 { 0.51 } else { 5.1 };
        assert!(
            (metres - truth).abs() <= tolerance,
            "order {id}: {metres} against {truth}"
        );
    }
    // The first stop is the grader's own segment: 0 m.
    assert_eq!(shown[0].2, 0.0);

    // A row tapped: its segment drawn wider, the row marked, the segment's card open with its order.
    let (id0, seg0) = (
        active[0]["id"].as_i64().unwrap(),
        active[0]["segment"].as_i64().unwrap(),
    );
    browser.click(&format!("#orders tr[data-id=\"{id0}\"] td.segment"));
    wait_for("the selection", || {
        run(&format!(
            "return document.querySelector('#map line[data-segment=\"{seg0}\"]').classList.contains('selected')
               && document.querySelector('#orders tr[data-id=\"{id0}\"]').classList.contains('selected')
               && !document.getElementById('card').hidden"
        )) == json!(true)
    });
    let card = run("return document.getElementById('card').textContent");
    let card = card.as_str().unwrap();
    assert!(card.contains(&format!("segment {seg0}")), "{card}");
    assert!(card.contains(&format!("#{id0}, open")), "{card}");

    // The map's furniture: the legend, a north arrow, a scale bar whose length is what it says.
    assert_eq!(
        run("return getComputedStyle(document.querySelector('.legend .iso-fh')).backgroundColor"),
        json!("rgb(198, 40, 40)")
    );
    assert_eq!(
        run("return document.getElementById('north').textContent"),
        json!("N↑")
    );
    let scale = run(
        "const svg = document.getElementById('map'), vb = svg.viewBox.baseVal;
         const px = Math.min(svg.clientWidth / vb.width, svg.clientHeight / vb.height);
         return [document.getElementById('scale-label').textContent,
                 document.getElementById('scale-bar').getBoundingClientRect().width, px];",
    );
    let label = scale[0].as_str().unwrap();
    let (bar_px, px_per_m) = (scale[1].as_f64().unwrap(), scale[2].as_f64().unwrap());
    let bar_m = shown_metres(label);
    // The bar's border box: its width plus the 2 px borders either side.
    assert!(
        (bar_px - 4.0 - bar_m * px_per_m).abs() < 1.0,
        "{label}: {bar_px} px at {px_per_m} px/m"
    );
    assert!((40.0..=130.0).contains(&bar_px), "{bar_px}");

    // Road incidents: a ring on the map for each, a row each; truck and sensor incidents listed.
    let road = get(&addr, "/api/incidents?view=grader");
    let maintenance = get(&addr, "/api/incidents?view=maintenance");
    let n_road = road["incidents"].as_array().unwrap().len();
    assert!(n_road >= 1, "the sample's planted rough segment: {road}");
    assert_eq!(
        run("return document.querySelectorAll('#road-incidents tbody tr').length"),
        json!(n_road)
    );
    assert_eq!(
        run("return document.querySelectorAll('#map circle.incident').length"),
        json!(n_road)
    );
    assert_eq!(
        run("return document.querySelectorAll('#maintenance tbody tr').length"),
        json!(maintenance["incidents"].as_array().unwrap().len())
    );
    // Load incidents listed too (before, the page showed them nowhere), and each truck's open incidents
    // of every cause but the road's counted in the fleet table.
    let load = get(&addr, "/api/incidents?cause=load");
    let load = load["incidents"].as_array().unwrap();
    assert!(!load.is_empty(), "the sample's off-centre loader");
    assert_eq!(
        run("return document.querySelectorAll('#load-incidents tbody tr').length"),
        json!(load.len())
    );

    // The fleet table: a row per truck of the summary, sortable by a tap on a heading (numbers as
    // numbers), up then down.
    let fleet = get(&addr, "/api/fleet");
    assert_eq!(fleet["available"], true, "{fleet}");
    assert_eq!(http(&addr, "GET", "/api/fleet?limit=3", &[], None).0, 400);
    let trucks = fleet["trucks"].as_array().unwrap();
    assert!(trucks.len() >= 3, "{fleet}");
    assert_eq!(
        run("return document.querySelectorAll('#trucks tbody tr').length"),
        json!(trucks.len())
    );
    let samples_col = run(
        "return [...document.querySelectorAll('#trucks th')].findIndex((h) => h.textContent === 'samples')",
    )
    .as_u64()
    .unwrap();
    let column = || -> Vec<(String, u64)> {
        run(&format!(
            "return [...document.querySelectorAll('#trucks tbody tr')]
               .map((r) => [r.dataset.truck, Number(r.children[{samples_col}].textContent)])"
        ))
        .as_array()
        .unwrap()
        .iter()
        .map(|v| (v[0].as_str().unwrap().to_string(), v[1].as_u64().unwrap()))
        .collect()
    };
    let mut expected: Vec<(String, u64)> = trucks
        .iter()
        .map(|t| {
            (
                t["truck"].as_str().unwrap().to_string(),
                t["samples"].as_u64().unwrap(),
            )
        })
        .collect();
    expected.sort_by(|a, b| a.1.cmp(&b.1).then(a.0.cmp(&b.0)));
    browser.click(&format!("#trucks th:nth-child({})", samples_col + 1));
    let up = column();
    assert_eq!(
        up.iter().map(|r| r.1).collect::<Vec<_>>(),
        expected.iter().map(|r| r.1).collect::<Vec<_>>()
    );
    for (truck, n) in &up {
        assert!(expected.contains(&(truck.clone(), *n)), "{truck}: {n}");
    }
    let open_col = run(
        "return [...document.querySelectorAll('#trucks th')].findIndex((h) => h.textContent === 'open incidents')",
    )
    .as_u64()
    .unwrap();
    for t in trucks {
        let truck = t["truck"].as_str().unwrap();
        let open = maintenance["incidents"]
            .as_array()
            .unwrap()
            .iter()
            .chain(load)
            .filter(|i| i["truck"] == truck)
            .count();
        assert_eq!(
            run(&format!(
                "return document.querySelector('#trucks tr[data-truck=\"{truck}\"]').children[{open_col}].textContent"
            )),
            json!(open.to_string()),
            "{truck}"
        );
    }
    browser.click(&format!("#trucks th:nth-child({})", samples_col + 1));
    let mut down: Vec<u64> = column().iter().map(|r| r.1).collect();
    down.reverse();
    assert_eq!(down, expected.iter().map(|r| r.1).collect::<Vec<_>>());
    assert_eq!(
        run(&format!(
            "return document.querySelector('#trucks th:nth-child({})').getAttribute('aria-sort')",
            samples_col + 1
        )),
        json!("descending")
    );

    // Touch targets of 44 px at least.
    let small = run(
        "return [...document.querySelectorAll('button')].map((b) => b.getBoundingClientRect())
           .filter((r) => r.height < 44 || r.width < 44).length",
    );
    assert_eq!(small, json!(0));
    browser.screenshot(&shots_dir().join(format!("grader-{name}-1500x1000.png")));

    // On a 1024 × 768 tablet the map and the queue's first rows are both above the fold.
    browser.viewport(1024, 768);
    wait_for("the map at 1024 px", || {
        run("const r = document.getElementById('map').getBoundingClientRect(); return r.right <= innerWidth && r.top < innerHeight;")
            == json!(true)
    });
    let fold = run(&format!(
        "window.scrollTo(0, 0); const r = document.querySelector('#orders tr[data-id=\"{}\"]').getBoundingClientRect();
         return [r.bottom, innerHeight, document.getElementById('map').getBoundingClientRect().bottom];",
        ids[0]
    ));
    assert!(
        fold[0].as_f64().unwrap() <= fold[1].as_f64().unwrap(),
        "the first order below the fold: {fold}"
    );
    assert!(
        fold[2].as_f64().unwrap() <= fold[1].as_f64().unwrap(),
        "{fold}"
    );
    // Side by side: the queue's first row beside the map, its buttons within the screen.
    let beside = run(&format!(
        "const r = document.querySelector('#orders tr[data-id=\"{}\"]').getBoundingClientRect();
         const m = document.getElementById('map').getBoundingClientRect();
         const b = document.querySelector('#orders tr[data-id=\"{}\"] button.done').getBoundingClientRect();
         return [r.top < m.bottom && r.left >= m.right, b.right <= innerWidth];",
        ids[0], ids[0]
    ));
    assert_eq!(beside, json!([true, true]));
    browser.screenshot(&shots_dir().join(format!("grader-{name}-1024x768.png")));

    // "graded" from the queue: the database has it, the order leaves the queue, the stops renumber.
    browser.click(&format!("#orders tr[data-id=\"{id0}\"] button.done"));
    wait_for("the order graded", || order_state(&addr, id0) == "done");
    wait_for("the queue without it", || {
        let ids = rows("Number(r.dataset.id)");
        ids.len() == by_priority.len() - 1 && !ids.contains(&json!(id0))
    });
    let stops: Vec<String> = rows("r.querySelector('.stop').textContent")
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    let mut sorted: Vec<usize> = stops.iter().map(|s| s.parse().unwrap()).collect();
    sorted.sort_unstable();
    assert_eq!(sorted, (1..=by_priority.len() - 1).collect::<Vec<_>>());

    // Nothing left loopback (every resource the page loaded came from the feed), and the console is
    // clean.
    let urls = run("return [location.href].concat(performance.getEntriesByType('resource').map((e) => e.name))");
    let prefix = format!("http://{addr}/");
    for u in urls.as_array().unwrap() {
        assert!(
            u.as_str().unwrap().starts_with(&prefix),
            "{u} left the feed"
        );
    }
    assert_eq!(browser.console_errors(), Vec::<String>::new());
}

/// The charts on the sample (#36): the truck health charts of the first truck drawn from
/// minutes.jsonl (their largest rack is the file's, to the rounding), another truck's on a tap of its
/// row, the segment card's G(n0) chart with its grading marked and the before/after of it once the
/// order is graded; no console error, nothing off loopback, screenshots at both sizes.
#[test]
fn the_charts_on_the_sample() {
    if !browser_available() {
        return;
    }
    // The built-in default config: the sample's own orders (the planted rough segment 47 first), no
    // threshold lowered to make orders appear.
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = (dir.path().join("out"), dir.path().join("orders.sqlite"));
    let config = dir.path().join("default.toml");
    std::fs::write(&config, "").unwrap();
    crate::common::replay_to(
        &crate::common::sample_logs(".csv"),
        &config,
        &out,
        Some(&db),
    );
    let (_server, addr) = serve(&out, &db, &[]);
    // The file's own extremes, per truck.
    let text = std::fs::read_to_string(out.join("minutes.jsonl")).unwrap();
    let mut rack_max: std::collections::BTreeMap<String, f64> = Default::default();
    for line in text.lines() {
        let v: Value = serde_json::from_str(line).unwrap();
        let m = rack_max
            .entry(v["truck"].as_str().unwrap().to_string())
            .or_insert(f64::MIN);
        *m = m.max(v["max_kpa"][0].as_f64().unwrap());
    }
    assert!(rack_max.len() >= 2, "{rack_max:?}");
    let browser = Browser::start();
    browser.viewport(1500, 1000);
    browser.go(&format!("http://{addr}/"));
    let run = |script: &str| browser.run(script);
    let points = |id: &str| {
        run(&format!(
            "const e = document.getElementById('{id}'); return e ? Number(e.dataset.points || 0) : 0"
        ))
        .as_u64()
        .unwrap()
    };
    wait_for("the truck charts", || {
        ["chart-torsion", "chart-bias", "chart-payload"]
            .iter()
            .all(|id| points(id) > 0)
    });
    let largest = |id: &str, series: usize| {
        run(&format!(
            "return Math.max(...charts.get('{id}').data[{series}].filter((v) => v !== null))"
        ))
        .as_f64()
        .unwrap()
    };
    let first = run("return healthTruck").as_str().unwrap().to_string();
    // The truck's open incidents beside its charts (truck, sensor and load): as the API has them.
    let open_of = |truck: &str| {
        ["view=maintenance", "cause=load"]
            .iter()
            .flat_map(|q| {
                get(&addr, &format!("/api/incidents?{q}"))["incidents"]
                    .as_array()
                    .unwrap()
                    .clone()
            })
            .filter(|i| i["truck"] == truck)
            .map(|i| i["kind"].as_str().unwrap().to_string())
            .collect::<Vec<_>>()
    };
    let kinds = open_of(&first);
    wait_for("the truck's incidents", || {
        let items = run("return [...document.querySelectorAll('#health-incidents li')].map((l) => l.textContent)");
        let items: Vec<String> = items
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect();
        if kinds.is_empty() {
            items == ["no open incident"]
        } else {
            items.len() == kinds.len()
                && kinds
                    .iter()
                    .all(|k| items.iter().any(|i| i.contains(k.as_str())))
        }
    });
    assert_eq!(largest("chart-torsion", 1), rack_max[&first], "{first}");
    assert_eq!(
        run("return document.querySelectorAll('#chart-torsion canvas').length"),
        json!(1)
    );
    // Another truck from its row of the fleet table.
    let other = rack_max.keys().find(|t| **t != first).unwrap().clone();
    browser.click(&format!("#trucks tr[data-truck=\"{other}\"]"));
    wait_for("the other truck's charts", || {
        run("return healthTruck") == json!(other)
            && run("return document.getElementById('health-note').textContent")
                .as_str()
                .unwrap_or("")
                .contains("minutes")
            && (largest("chart-torsion", 1) - rack_max[&other]).abs() < 1e-9
    });
    assert_eq!(
        run("return document.getElementById('truck-pick').value"),
        json!(other)
    );
    // The last 12 hours: the other truck's second shift only, in finer buckets.
    let whole = run("return charts.get('chart-torsion').data[0].length")
        .as_u64()
        .unwrap();
    let minutes_all = get(&addr, &format!("/api/series/truck?truck={other}"))["minutes"]
        .as_u64()
        .unwrap();
    run("const s = document.getElementById('health-span'); s.value = '43200000'; s.dispatchEvent(new Event('change'));");
    let last12 = get(
        &addr,
        &format!("/api/series/truck?truck={other}&span_ms=43200000"),
    );
    let minutes_12h = last12["minutes"].as_u64().unwrap();
    assert!(
        minutes_12h > 0 && minutes_12h < minutes_all,
        "{minutes_12h} of {minutes_all}"
    );
    wait_for("the last 12 h", || {
        run("return document.getElementById('health-note').textContent")
            .as_str()
            .unwrap_or("")
            .starts_with(&format!("— {minutes_12h} minutes"))
    });
    assert!(whole > 0);
    browser.run("document.getElementById('health').scrollIntoView()");
    browser.screenshot(&shots_dir().join("health-1500x1000.png"));

    // The card of the segment of the top order: its G(n0) chart; graded, the grading is marked and
    // compared.
    let orders = get(&addr, "/api/orders");
    let top = orders
        .as_array()
        .unwrap()
        .iter()
        .max_by(|a, b| {
            a["priority"]
                .as_f64()
                .unwrap()
                .total_cmp(&b["priority"].as_f64().unwrap())
        })
        .unwrap()
        .clone();
    let (id, segment) = (
        top["id"].as_i64().unwrap(),
        top["segment"].as_i64().unwrap(),
    );
    assert_eq!(
        segment, 47,
        "the sample's planted rough segment tops the queue: {orders}"
    );
    browser.run("window.scrollTo(0, 0)");
    browser.click(&format!("#orders tr[data-id=\"{id}\"] td.segment"));
    wait_for("the segment chart", || points("chart-segment") > 0);
    // Frame damage per pass from /api/fatigue, and the passes and tonnage of the series.
    let fatigue = get(&addr, "/api/fatigue");
    let ranked = fatigue["segments"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["segment"] == segment)
        .cloned();
    let card = run("return document.getElementById('card-body').textContent")
        .as_str()
        .unwrap()
        .to_string();
    if let Some(r) = ranked {
        // JavaScript's toExponential(2) and Rust's {:.2e} write the same: 1.06e-7.
        let shown = format!("{:.2e}", r["damage_per_pass"].as_f64().unwrap());
        assert!(card.contains("frame damage per pass"), "{card}");
        assert!(card.contains(&shown), "{shown} in {card}");
    }
    wait_for("the passes and tonnage", || {
        run("return document.getElementById('chart-segment-note').textContent")
            .as_str()
            .unwrap_or("")
            .contains("hauled over it")
    });
    let series = get(&addr, &format!("/api/series/segment?segment={segment}"));
    assert!(series["passes"]
        .as_array()
        .unwrap()
        .iter()
        .any(|p| p.as_u64().unwrap() > 0));
    assert!(
        run("return document.getElementById('chart-segment-note').textContent")
            .as_str()
            .unwrap()
            .contains("not graded")
    );
    // Graded five minutes after it opened: passes before it and after it.
    let graded_ms = top["opened_ms"].as_i64().unwrap() + 300_000;
    let (status, body) = http(
        &addr,
        "POST",
        &format!("/api/orders/{id}/done"),
        &[],
        Some(&format!("{{\"at_ms\": {graded_ms}}}")),
    );
    assert_eq!(status, 200, "{body}");
    wait_for("the grading on the card", || {
        run("return document.getElementById('chart-segment-note').textContent")
            .as_str()
            .unwrap_or("")
            .contains("before")
    });
    let after = get(&addr, &format!("/api/series/segment?segment={segment}"));
    assert_eq!(after["gradings"], json!([graded_ms]));
    assert_eq!(after["last_grading"]["graded_ms"], json!(graded_ms));
    assert!(after["last_grading"]["before"]["passes"].as_u64().unwrap() > 0);
    browser.screenshot(&shots_dir().join("segment-card-1500x1000.png"));
    browser.viewport(1024, 768);
    wait_for("the card at 1024 px", || points("chart-segment") > 0);
    browser.screenshot(&shots_dir().join("segment-card-1024x768.png"));
    browser.run("document.getElementById('health').scrollIntoView()");
    browser.screenshot(&shots_dir().join("health-1024x768.png"));

    // A truck without minutes (a folder of an older replay, a truck not yet heard from): no other
    // truck's lines stay on its charts (found from outside), and no console error.
    run("pickTruck('HT999')");
    wait_for("the empty charts", || {
        points("chart-torsion") == 0
            && run("return document.querySelectorAll('#chart-torsion canvas').length") == json!(0)
    });
    assert!(
        run("return document.getElementById('chart-torsion').textContent")
            .as_str()
            .unwrap()
            .contains("no minutes")
    );

    let urls = run("return [location.href].concat(performance.getEntriesByType('resource').map((e) => e.name))");
    let prefix = format!("http://{addr}/");
    for u in urls.as_array().unwrap() {
        assert!(
            u.as_str().unwrap().starts_with(&prefix),
            "{u} left the feed"
        );
    }
    assert_eq!(browser.console_errors(), Vec::<String>::new());
}

/// `feed.units = "us"` and the site's `time_zone` on the page: alert times in Perth's time, peaks in
/// psi, the fleet table's payload in short tons and the torsion limit in psi; `GET /api/view` says so.
#[test]
fn the_dashboard_shows_the_configured_units_and_time_zone() {
    if !browser_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let shown = dir.path().join("view.toml");
    std::fs::write(
        &shown,
        "time_zone = \"Australia/Perth\"\n[feed]\nunits = \"us\"\n",
    )
    .unwrap();
    let (_server, addr) = serve(&out, &db, &["--config", shown.to_str().unwrap()]);
    assert_eq!(
        get(&addr, "/api/view"),
        json!({"units": "us", "time_zone": "Australia/Perth", "torsion_kpa": 8500.0,
            "grading_g_n0_e6_m3": 2048.0, "compare_passes": 20})
    );
    let browser = Browser::start();
    browser.go(&format!("http://{addr}/"));
    let run = |script: &str| browser.run(script);
    wait_for("the page", || {
        run("return document.querySelectorAll('#alerts tbody tr').length").as_u64() > Some(0)
            && run("return document.querySelectorAll('#trucks tbody tr').length").as_u64() > Some(0)
    });
    let rows = run(
        "return [...document.querySelectorAll('#alerts tbody tr')].map((r) => [...r.children].map((c) => c.textContent))",
    );
    let page = get(&addr, "/api/alerts?limit=50");
    let perth = jiff::tz::TimeZone::get("Australia/Perth").unwrap();
    let expected: Vec<Value> = page["alerts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| {
            let ms = haulmon_core::time::parse_rfc3339_ms(a["start"].as_str().unwrap()).unwrap();
            let local = jiff::Timestamp::from_millisecond(ms)
                .unwrap()
                .to_zoned(perth.clone());
            let peak = a["peak"].as_f64().unwrap();
            let peak = match a["unit"].as_str().unwrap() {
                "kPa" => format!("{:.0} psi", peak * 0.1450377377),
                "t" => format!("{:.1} short tons", peak * 1.1023113109),
                other => format!("{peak} {other}"),
            };
            json!([
                format!("{} GMT+8", local.strftime("%Y-%m-%d %H:%M:%S")),
                a["truck"],
                a["kind"],
                a["severity"],
                peak
            ])
        })
        .collect();
    let rows = rows.as_array().unwrap();
    assert_eq!(rows.len(), expected.len());
    for r in rows {
        assert!(expected.contains(r), "{r} is none of {expected:?}");
    }
    let heads =
        run("return [...document.querySelectorAll('#trucks th')].map((h) => h.textContent)");
    let heads: Vec<&str> = heads
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h.as_str().unwrap())
        .collect();
    assert!(heads.contains(&"mean payload short tons"), "{heads:?}");
    assert!(heads.contains(&"time beyond ±1,233 psi s"), "{heads:?}");
    assert!(heads.contains(&"static rack psi"), "{heads:?}");
}

/// `haulmon serve` on a fixed port, its address once it listens.
fn serve_on(out: &Path, db: &Path, port: u16) -> Killed {
    use std::io::BufRead;
    let mut child = crate::common::command()
        .args([
            "serve",
            "--out",
            out.to_str().unwrap(),
            "--orders",
            db.to_str().unwrap(),
        ])
        .args(["--bind", &format!("127.0.0.1:{port}")])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .expect("start haulmon serve");
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert!(line.starts_with("listening on"), "{line}");
    Killed(child)
}

/// The server stops and starts again on its port: the open page's stream reconnects by itself, is told
/// `resync` (its last event came from before the restart), loads everything again and so shows what
/// changed meanwhile (an order graded from the CLI while no server ran).
#[test]
fn after_a_restart_the_page_reconnects_and_catches_up() {
    if !browser_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let port = crate::serve::free_port();
    let server = serve_on(&out, &db, port);
    let addr = format!("127.0.0.1:{port}");
    let browser = Browser::start();
    browser.go(&format!("http://{addr}/"));
    let run = |script: &str| browser.run(script);
    let live = || {
        run("return document.getElementById('status').textContent")
            .as_str()
            .unwrap_or("")
            .ends_with("live")
    };
    wait_for("the page", || {
        live() && run("return document.body.dataset.loads") == json!("1")
    });
    let id = get(&addr, "/api/orders")
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["state"] == "open")
        .unwrap()["id"]
        .as_i64()
        .unwrap();
    drop(server);
    wait_for("the page to see the server gone", || {
        run("return document.getElementById('status').textContent")
            .as_str()
            .unwrap_or("")
            .contains("retrying")
    });
    let done = haulmon(&[
        "orders",
        "--db",
        db.to_str().unwrap(),
        "done",
        &id.to_string(),
    ]);
    assert!(done.status.success());
    let _again = serve_on(&out, &db, port);
    wait_for("the reload after resync", || {
        run("return document.body.dataset.loads") == json!("2") && live()
    });
    assert_eq!(
        run(&format!(
            "return document.querySelector('#orders tr[data-id=\"{id}\"]').dataset.state"
        )),
        json!("done")
    );
    assert_eq!(
        browser
            .console_errors()
            .iter()
            .filter(|e| !e.contains("/api/"))
            .count(),
        0
    );
}

/// A FIFO put in place of summary.json while `serve` runs (found from outside: the folder watcher blocked
/// in `open` for good, and no later summary or segment report was taken until a restart): it is no
/// regular file and is skipped, and the next real summary is served.
#[test]
fn a_fifo_as_the_summary_does_not_stop_the_feed() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (_server, addr) = serve(&out, &db, &[]);
    let before = get(&addr, "/api/fleet");
    let samples = before["trucks"][0]["samples"].as_u64().unwrap();
    let summary = out.join("summary.json");
    let text = std::fs::read_to_string(&summary).unwrap();
    std::fs::remove_file(&summary).unwrap();
    let made = std::process::Command::new("mkfifo")
        .arg(&summary)
        .status()
        .unwrap();
    assert!(made.success());
    // The watcher looks once a second: let it find the FIFO.
    std::thread::sleep(std::time::Duration::from_millis(2500));
    let mut v: Value = serde_json::from_str(&text).unwrap();
    v["trucks"][0]["samples"] = json!(samples + 1);
    let tmp = out.join("summary.json.new");
    std::fs::write(&tmp, v.to_string()).unwrap();
    std::fs::rename(&tmp, &summary).unwrap();
    wait_for("the new summary", || {
        get(&addr, "/api/fleet")["trucks"][0]["samples"] == json!(samples + 1)
    });
}
