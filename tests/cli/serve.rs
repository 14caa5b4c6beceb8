//! `haulmon serve` end to end: the JSON API and its work-order actions, Server-Sent Events, the token
//! rule, and the dashboard in a real headless Chromium driven over WebDriver (chromedriver). The browser
//! part needs Debian's `chromium` and `chromium-driver`; `.ci/run` installs them and sets
//! HAULMON_REQUIRE_BROWSER=1 so that their absence fails the test there instead of skipping it.

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::common::{haulmon, replay_to, sample_logs};

/// Kills the child when dropped, so a failing assertion leaves no server behind.
pub(crate) struct Killed(pub(crate) Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// One HTTP/1.1 request (Connection: close); returns status and body.
pub(crate) fn http(
    addr: &str,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: Option<&str>,
) -> (u16, String) {
    let (status, _, body) = http_full(addr, method, path, headers, body);
    (status, body)
}

/// One read of what the server sent, again when a signal interrupted it: the test process has
/// iceoryx2's signal handlers once a live test has made a node in it, and a signal to it (SIGCONT,
/// SIGURG and others) then ends a blocking read with EINTR.
fn read_some(s: &mut TcpStream, buf: &mut [u8]) -> usize {
    loop {
        match s.read(buf) {
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            other => return other.unwrap(),
        }
    }
}

/// [`http`] with the response head as well (lower case, as `name: value` lines).
fn http_full(
    addr: &str,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: Option<&str>,
) -> (u16, String, String) {
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let mut req = format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n");
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    let body = body.unwrap_or("");
    req.push_str(&format!(
        "Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    ));
    s.write_all(req.as_bytes()).unwrap();
    // Read the head, then Content-Length bytes if given (chromedriver keeps connections open), else to
    // the end.
    let mut raw = Vec::new();
    let mut buf = [0u8; 65536];
    let head_end = loop {
        if let Some(i) = raw.windows(4).position(|w| w == b"\r\n\r\n") {
            break i + 4;
        }
        let n = read_some(&mut s, &mut buf);
        assert!(n > 0, "connection closed before the response head");
        raw.extend_from_slice(&buf[..n]);
    };
    let head_text = String::from_utf8_lossy(&raw[..head_end]).to_ascii_lowercase();
    let length = head_text
        .lines()
        .find_map(|l| l.strip_prefix("content-length:"))
        .and_then(|v| v.trim().parse::<usize>().ok());
    match length {
        Some(n) => {
            while raw.len() < head_end + n {
                let k = read_some(&mut s, &mut buf);
                assert!(k > 0, "connection closed before the body ended");
                raw.extend_from_slice(&buf[..k]);
            }
        }
        None => {
            let _ = s.read_to_end(&mut raw);
        }
    }
    let text = String::from_utf8_lossy(&raw).into_owned();
    let (head, rest) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let status = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    // Undo chunked transfer encoding if the server used it.
    let body = if head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        let mut out = String::new();
        let mut r = rest;
        while let Some((size, after)) = r.split_once("\r\n") {
            let n = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
            if n == 0 || after.len() < n {
                break;
            }
            out.push_str(&after[..n]);
            r = after[n..].trim_start_matches("\r\n");
        }
        out
    } else {
        rest.to_string()
    };
    (status, head.to_ascii_lowercase(), body)
}

pub(crate) fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A replay of the sample with work orders open (as in tests/cli/orders.rs).
pub(crate) fn prepared(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    prepared_with(dir, "")
}

/// [`prepared`] with more `[segments]` keys.
fn prepared_with(dir: &Path, segments: &str) -> (std::path::PathBuf, std::path::PathBuf) {
    let config = dir.join("c.toml");
    std::fs::write(
        &config,
        format!("[segments]\ngrading_g_n0_m3 = 300e-6\n{segments}"),
    )
    .unwrap();
    let (out, db) = (dir.join("out"), dir.join("orders.sqlite"));
    replay_to(&sample_logs(".csv"), &config, &out, Some(&db));
    (out, db)
}

/// Start `haulmon serve` on a free port; returns the process and "127.0.0.1:PORT".
pub(crate) fn serve(out: &Path, db: &Path, extra: &[&str]) -> (Killed, String) {
    let mut child = crate::common::command()
        .args([
            "serve",
            "--out",
            out.to_str().unwrap(),
            "--orders",
            db.to_str().unwrap(),
            "--bind",
            "127.0.0.1:0",
        ])
        .args(extra)
        .stdout(Stdio::piped())
        .spawn()
        .expect("start haulmon serve");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .strip_prefix("listening on http://")
        .and_then(|a| a.strip_suffix('/'))
        .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
        .to_string();
    (Killed(child), addr)
}

#[test]
fn api_actions_events_and_the_token_rule() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (_server, addr) = serve(&out, &db, &[]);
    let (status, body) = http(&addr, "GET", "/api/orders", &[], None);
    assert_eq!(status, 200);
    let orders: Value = serde_json::from_str(&body).unwrap();
    let first = orders
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["state"] == "open")
        .expect("an open order");
    let id = first["id"].as_i64().unwrap();
    let (status, body) = http(
        &addr,
        "POST",
        &format!("/api/orders/{id}/ack"),
        &[],
        Some(r#"{"at_ms": 1561990000000}"#),
    );
    assert_eq!(status, 200, "{body}");
    let acked: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(
        (acked["state"].as_str(), acked["acknowledged_ms"].as_i64()),
        (Some("acknowledged"), Some(1561990000000))
    );
    // Acknowledging twice is a conflict, an unknown order a 404.
    assert_eq!(
        http(&addr, "POST", &format!("/api/orders/{id}/ack"), &[], None).0,
        409
    );
    assert_eq!(
        http(&addr, "POST", "/api/orders/99999/done", &[], None).0,
        404
    );
    // A body must carry an integer time within the calendar: otherwise 400, and the order is untouched.
    for bad in [
        "{}",
        r#"{"at_ms": "soon"}"#,
        r#"{"at_ms": 1.5e12}"#,
        r#"{"at_ms": 9223372036854775807}"#,
        r#"{"at_ms": -9223372036854775808}"#,
    ] {
        let (status, body) = http(
            &addr,
            "POST",
            &format!("/api/orders/{id}/done"),
            &[],
            Some(bad),
        );
        assert_eq!(status, 400, "{bad}: {body}");
    }
    assert_eq!(order_state(&addr, id), "acknowledged");
    let (status, geo) = http(&addr, "GET", "/api/segments.geojson", &[], None);
    assert_eq!(status, 200);
    assert_eq!(
        serde_json::from_str::<Value>(&geo).unwrap()["type"],
        "FeatureCollection"
    );
    assert_eq!(http(&addr, "GET", "/api/alerts", &[], None).0, 200);

    // The event stream opens with the order list, and a change made elsewhere (the CLI, on the same
    // database) arrives as a new `orders` event.
    let mut s = TcpStream::connect(&addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(format!("GET /api/events HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes())
        .unwrap();
    let mut seen = String::new();
    let mut buf = [0u8; 65536];
    let deadline = Instant::now() + Duration::from_secs(10);
    while !seen.contains("event: orders") && Instant::now() < deadline {
        let n = read_some(&mut s, &mut buf);
        seen.push_str(&String::from_utf8_lossy(&buf[..n]));
    }
    assert!(
        seen.contains("text/event-stream") && seen.contains("event: orders"),
        "{seen}"
    );
    let o = haulmon(&[
        "orders",
        "--db",
        db.to_str().unwrap(),
        "done",
        &id.to_string(),
        "--at",
        "2019-07-02T12:00:00Z",
    ]);
    assert!(o.status.success());
    seen.clear();
    while !seen.contains(r#""state":"done""#) && Instant::now() < deadline + Duration::from_secs(5)
    {
        let n = read_some(&mut s, &mut buf);
        seen.push_str(&String::from_utf8_lossy(&buf[..n]));
    }
    assert!(
        seen.contains("event: orders") && seen.contains(r#""state":"done""#),
        "{seen}"
    );

    // The token rule: another address needs a token; with one, every request must carry it.
    let o = haulmon(&[
        "serve",
        "--out",
        out.to_str().unwrap(),
        "--orders",
        db.to_str().unwrap(),
        "--bind",
        "0.0.0.0:0",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--token"));
    let (_guarded, gaddr) = serve(&out, &db, &["--token", "s3cret"]);
    assert_eq!(http(&gaddr, "GET", "/api/orders", &[], None).0, 401);
    assert_eq!(http(&gaddr, "GET", "/", &[], None).0, 401);
    assert_eq!(
        http(
            &gaddr,
            "GET",
            "/api/orders",
            &[("Authorization", "Bearer wrong")],
            None
        )
        .0,
        401
    );
    assert_eq!(
        http(
            &gaddr,
            "GET",
            "/api/orders",
            &[("Authorization", "Bearer s3cret")],
            None
        )
        .0,
        200
    );
    assert_eq!(
        http(&gaddr, "GET", "/api/orders?token=s3cret", &[], None).0,
        200
    );
}

/// WebDriver call: returns the `value` of the response.
pub(crate) fn wd(port: u16, method: &str, path: &str, body: Value) -> Value {
    let (status, text) = http(
        &format!("127.0.0.1:{port}"),
        method,
        path,
        &[],
        Some(&body.to_string()),
    );
    let v: Value =
        serde_json::from_str(&text).unwrap_or_else(|_| panic!("webdriver {path}: {status} {text}"));
    assert!(status == 200, "webdriver {method} {path}: {status} {text}");
    v["value"].clone()
}

pub(crate) fn wait_for(what: &str, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + Duration::from_secs(20);
    while !f() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

/// Whether the browser tests can run here; where HAULMON_REQUIRE_BROWSER is set (CI), they must.
pub(crate) fn browser_available() -> bool {
    if Path::new(CHROMIUM).exists() && Path::new(CHROMEDRIVER).exists() {
        return true;
    }
    assert!(
        std::env::var_os("HAULMON_REQUIRE_BROWSER").is_none(),
        "HAULMON_REQUIRE_BROWSER is set but {CHROMIUM} or {CHROMEDRIVER} is missing (apt-get install chromium chromium-driver)"
    );
    eprintln!("skipping the browser test: install chromium and chromium-driver to run it");
    false
}

#[test]
fn dashboard_in_headless_chromium() {
    if !browser_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (_server, addr) = serve(&out, &db, &[]);
    let segments: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("segments.json")).unwrap()).unwrap();
    drive_dashboard(&addr, &db, segments.as_array().unwrap().len() as i64, 0);
}

/// A replay that learned its road network (`segments.site = "learn"`): `haulmon serve` serves the
/// network it wrote (site.learned.geojson) and the dashboard draws each road under the segments. Before,
/// the dashboard drew segments only, and `serve` served an empty network for such a folder.
#[test]
fn the_dashboard_draws_the_learned_road_network() {
    if !browser_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared_with(dir.path(), "site = \"learn\"\n");
    let roads: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("site.learned.geojson")).unwrap())
            .unwrap();
    let n_roads = roads["features"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["geometry"]["type"] == "LineString")
        .count() as i64;
    assert!(n_roads >= 2, "{roads}");
    let (_server, addr) = serve(&out, &db, &[]);
    let (_, served) = http(&addr, "GET", "/api/roads.geojson", &[], None);
    assert_eq!(serde_json::from_str::<Value>(&served).unwrap(), roads);
    let segments: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("segments.json")).unwrap()).unwrap();
    drive_dashboard(
        &addr,
        &db,
        segments.as_array().unwrap().len() as i64,
        n_roads,
    );
}

/// The dashboard at `addr` in headless Chromium over WebDriver: every one of `n_segments` segments drawn
/// in a class colour, each of `n_roads` learned roads drawn, every work order listed, the stream
/// connected; *acknowledge* clicked updates the row and `db`; a change made from the CLI reaches the open
/// page.
pub(crate) fn drive_dashboard(addr: &str, db: &Path, n_segments: i64, n_roads: i64) {
    let browser = Browser::start();
    let (port, sid) = (browser.port, browser.sid.clone());
    let run = |script: &str| browser.run(script);
    browser.go(&format!("http://{addr}/"));

    let (_, orders) = http(addr, "GET", "/api/orders", &[], None);
    let n_orders = serde_json::from_str::<Value>(&orders)
        .unwrap()
        .as_array()
        .unwrap()
        .len() as i64;
    // Every segment drawn on the mine grid, every work order listed, and the live stream connected.
    wait_for("the dashboard to draw", || {
        run("return document.querySelectorAll('#map line').length") == json!(n_segments)
            && run("return document.querySelectorAll('#map polyline.road').length")
                == json!(n_roads)
            && run("return document.querySelectorAll('#orders tr[data-id]').length")
                == json!(n_orders)
            && run("return document.getElementById('status').textContent")
                .as_str()
                .unwrap_or("")
                .ends_with("live")
    });
    // The styles come from /dashboard.css (the Content-Security-Policy applies no inline style): the
    // legend in its class colours, the map at its height.
    assert_eq!(
        run("return getComputedStyle(document.querySelector('.legend .iso-abc')).backgroundColor"),
        json!("rgb(46, 125, 50)")
    );
    assert_eq!(
        run("return getComputedStyle(document.getElementById('map')).height"),
        json!("460px")
    );
    // A rough segment is drawn in its class colour, not the no-estimate grey.
    assert_ne!(
        run("return document.querySelector('#map line').getAttribute('stroke')"),
        json!("#9e9e9e")
    );

    // Click "acknowledge" on the first open order; the row updates and the database has it.
    let id = run("const r = document.querySelector('#orders tr[data-state=\"open\"]'); return r ? Number(r.dataset.id) : null;");
    let id = id.as_i64().expect("an open order in the table");
    // Find and click; a row redrawn by a live update between the two is found again.
    let css = format!("#orders tr[data-id=\"{id}\"] button.ack");
    let mut clicked = false;
    for _ in 0..10 {
        let found = wd(
            port,
            "POST",
            &format!("/session/{sid}/element"),
            json!({"using": "css selector", "value": css}),
        );
        let element = found
            .as_object()
            .unwrap()
            .values()
            .next()
            .unwrap()
            .as_str()
            .unwrap()
            .to_string();
        let (status, _) = http(
            &format!("127.0.0.1:{port}"),
            "POST",
            &format!("/session/{sid}/element/{element}/click"),
            &[],
            Some("{}"),
        );
        if status == 200 {
            clicked = true;
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    assert!(clicked, "could not click {css}");
    wait_for("the row to show acknowledged", || {
        run(&format!(
            "return document.querySelector('#orders tr[data-id=\"{id}\"]').dataset.state"
        )) == json!("acknowledged")
    });
    assert_eq!(order_state(addr, id), "acknowledged");
    // A change from outside (the CLI marks it graded) reaches the open page through the event stream.
    let out_cli = haulmon(&[
        "orders",
        "--db",
        db.to_str().unwrap(),
        "done",
        &id.to_string(),
    ]);
    assert!(out_cli.status.success());
    wait_for("the live update", || {
        run(&format!(
            "return document.querySelector('#orders tr[data-id=\"{id}\"]').dataset.state"
        )) == json!("done")
    });
}

/// Headless Chromium under chromedriver, one WebDriver session; both end when this is dropped.
pub(crate) struct Browser {
    pub(crate) port: u16,
    pub(crate) sid: String,
    _driver: Killed,
}

impl Browser {
    pub(crate) fn start() -> Browser {
        let port = free_port();
        let driver = Killed(
            Command::new(CHROMEDRIVER)
                .arg(format!("--port={port}"))
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("start chromedriver"),
        );
        wait_for("chromedriver", || {
            TcpStream::connect(("127.0.0.1", port)).is_ok()
        });
        let session = wd(
            port,
            "POST",
            "/session",
            json!({"capabilities": {"alwaysMatch": {"browserName": "chrome", "goog:chromeOptions": {
                "binary": CHROMIUM,
                "args": ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"]},
                // The page's console, for the tests that check it has no errors.
                "goog:loggingPrefs": {"browser": "ALL"}}}}),
        );
        let sid = session["sessionId"].as_str().unwrap().to_string();
        Browser {
            port,
            sid,
            _driver: driver,
        }
    }

    /// A WebDriver command of this session (`path` after `/session/ID`); its `value`.
    pub(crate) fn call(&self, method: &str, path: &str, body: Value) -> Value {
        wd(
            self.port,
            method,
            &format!("/session/{}{path}", self.sid),
            body,
        )
    }

    /// Run `script` in the current page (or frame); what it returns.
    pub(crate) fn run(&self, script: &str) -> Value {
        self.call(
            "POST",
            "/execute/sync",
            json!({"script": script, "args": []}),
        )
    }

    pub(crate) fn go(&self, url: &str) {
        self.call("POST", "/url", json!({ "url": url }));
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = http(
            &format!("127.0.0.1:{}", self.port),
            "DELETE",
            &format!("/session/{}", self.sid),
            &[],
            Some("{}"),
        );
    }
}

/// Send raw bytes (write errors ignored: the server may answer before reading everything) and return
/// the status code of the answer, 0 when there is none.
fn raw_status(addr: &str, request: &[u8]) -> u16 {
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let _ = s.write_all(request);
    let mut head = Vec::new();
    let mut buf = [0u8; 4096];
    while !head.windows(2).any(|w| w == b"\r\n") {
        match s.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => head.extend_from_slice(&buf[..n]),
        }
    }
    String::from_utf8_lossy(&head)
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0)
}

pub(crate) fn order_state(addr: &str, id: i64) -> String {
    let (_, body) = http(addr, "GET", "/api/orders", &[], None);
    let all: Value = serde_json::from_str(&body).unwrap();
    all.as_array()
        .unwrap()
        .iter()
        .find(|o| o["id"] == id)
        .unwrap()["state"]
        .as_str()
        .unwrap()
        .to_string()
}

fn open_ids(addr: &str) -> Vec<i64> {
    let (_, body) = http(addr, "GET", "/api/orders", &[], None);
    let all: Value = serde_json::from_str(&body).unwrap();
    all.as_array()
        .unwrap()
        .iter()
        .filter(|o| o["state"] == "open")
        .map(|o| o["id"].as_i64().unwrap())
        .collect()
}

/// Each of these killed, fooled or flooded `haulmon serve` at 8111aae: a declared body of a petabyte
/// (abort), oversize heads, URLs and bodies (200), an HTTP/2.0 request line (no reply), a forged form
/// post from another origin and a foreign Host (200), 20 racing acknowledgements (up to 11 succeeded).
#[test]
fn no_request_kills_floods_or_fools_the_feed() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (_server, addr) = serve(&out, &db, &[]);
    let host = format!("Host: {addr}\r\n");

    let huge = format!(
        "POST /api/orders/1/ack HTTP/1.1\r\n{host}Content-Type: application/json\r\nContent-Length: 1000000000000000\r\n\r\n0123456789"
    );
    assert_eq!(raw_status(&addr, huge.as_bytes()), 413);
    let big_header = format!(
        "GET /api/orders HTTP/1.1\r\n{host}X-Big: {}\r\n\r\n",
        "a".repeat(20_000)
    );
    assert_eq!(raw_status(&addr, big_header.as_bytes()), 431);
    let many: String = (0..200).map(|i| format!("X-H{i}: v\r\n")).collect();
    let many_headers = format!("GET /api/orders HTTP/1.1\r\n{host}{many}\r\n");
    assert_eq!(raw_status(&addr, many_headers.as_bytes()), 431);
    let long_url = format!(
        "GET /api/orders?x={} HTTP/1.1\r\n{host}\r\n",
        "a".repeat(20_000)
    );
    assert_eq!(raw_status(&addr, long_url.as_bytes()), 414);
    let big_body = format!(
        "POST /api/orders/1/ack HTTP/1.1\r\n{host}Content-Type: application/json\r\nContent-Length: 100000\r\n\r\n{}",
        " ".repeat(100_000)
    );
    assert_eq!(raw_status(&addr, big_body.as_bytes()), 413);
    assert_eq!(
        raw_status(&addr, format!("GET / HTTP/2.0\r\n{host}\r\n").as_bytes()),
        505
    );
    assert_eq!(raw_status(&addr, b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"), 505);
    // Still serving after all of that.
    assert_eq!(http(&addr, "GET", "/api/orders", &[], None).0, 200);

    // Cross-site forgery: a form from another page, JSON from another origin, a rebinding Host.
    let id = open_ids(&addr)[0];
    let form = format!(
        "POST /api/orders/{id}/ack HTTP/1.1\r\n{host}Origin: http://evil.example\r\nContent-Type: application/x-www-form-urlencoded\r\nContent-Length: 17\r\n\r\nat_ms=1561990000000"
    );
    assert_eq!(raw_status(&addr, form.as_bytes()), 415);
    let path = format!("/api/orders/{id}/done");
    let body = Some(r#"{"at_ms": 1561990000000}"#);
    assert_eq!(
        http(
            &addr,
            "POST",
            &path,
            &[("Origin", "http://evil.example")],
            body
        )
        .0,
        403
    );
    assert_eq!(
        http(
            &addr,
            "POST",
            &path,
            &[("Sec-Fetch-Site", "cross-site")],
            body
        )
        .0,
        403
    );
    let rebound = "GET /api/orders HTTP/1.1\r\nHost: evil.example:8642\r\n\r\n".to_string();
    assert_eq!(raw_status(&addr, rebound.as_bytes()), 403);
    assert_eq!(order_state(&addr, id), "open");

    // 20 racing acknowledgements of one order: exactly one succeeds, and the history has one.
    let racers: Vec<_> = (0..20)
        .map(|i| {
            let (addr, path) = (addr.clone(), format!("/api/orders/{id}/ack"));
            std::thread::spawn(move || {
                let body = format!(r#"{{"at_ms": {}, "by": "crew {i}"}}"#, 1561990000000i64 + i);
                http(
                    &addr,
                    "POST",
                    &path,
                    &[("Origin", &format!("http://{addr}"))],
                    Some(&body),
                )
                .0
            })
        })
        .collect();
    let codes: Vec<u16> = racers.into_iter().map(|t| t.join().unwrap()).collect();
    assert_eq!(codes.iter().filter(|&&c| c == 200).count(), 1, "{codes:?}");
    assert_eq!(codes.iter().filter(|&&c| c == 409).count(), 19, "{codes:?}");
    let history = haulmon(&[
        "orders",
        "--db",
        db.to_str().unwrap(),
        "history",
        &id.to_string(),
    ]);
    let text = String::from_utf8_lossy(&history.stdout);
    assert_eq!(text.matches("acknowledged").count(), 1, "{text}");
    assert!(
        text.contains("by crew "),
        "the audit names who acted: {text}"
    );
}

/// Read an event stream until `until` holds of what arrived; returns it.
fn read_stream(s: &mut TcpStream, until: impl Fn(&str) -> bool) -> String {
    let mut seen = String::new();
    let mut buf = [0u8; 65536];
    let deadline = Instant::now() + Duration::from_secs(10);
    while !until(&seen) {
        assert!(
            Instant::now() < deadline,
            "stream gave only {}",
            &seen[..seen.len().min(500)]
        );
        if let Ok(n) = s.read(&mut buf) {
            assert!(n > 0, "stream closed after {seen}");
            seen.push_str(&String::from_utf8_lossy(&buf[..n]));
        }
    }
    seen
}

/// A new event stream once a slot is free, read until `until` holds. The server frees a dropped
/// stream's slot when its connection task sees the close, which can come after the next connect; a
/// 503 "too many event streams" is retried until then, within a deadline.
fn stream_when_free(
    addr: &str,
    last_event_id: Option<&str>,
    until: impl Fn(&str) -> bool,
) -> (TcpStream, String) {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let mut s = stream(addr, last_event_id);
        let mut seen = String::new();
        let mut buf = [0u8; 65536];
        while !until(&seen) {
            if seen.starts_with("HTTP/1.1 503") && seen.contains("\r\n\r\n") {
                break;
            }
            assert!(Instant::now() < deadline, "stream gave only {seen}");
            if let Ok(n) = s.read(&mut buf) {
                assert!(n > 0, "stream closed after {seen}");
                seen.push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        }
        if until(&seen) {
            return (s, seen);
        }
        assert!(
            Instant::now() < deadline,
            "no event stream slot came free: {seen}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn stream(addr: &str, last_event_id: Option<&str>) -> TcpStream {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let resume = last_event_id.map_or(String::new(), |id| format!("Last-Event-ID: {id}\r\n"));
    write!(
        s,
        "GET /api/events HTTP/1.1\r\nHost: {addr}\r\n{resume}\r\n"
    )
    .unwrap();
    s
}

/// The last `id:` in what a stream sent.
fn last_id(seen: &str) -> String {
    seen.lines()
        .rev()
        .find_map(|l| l.strip_prefix("id: "))
        .unwrap()
        .trim()
        .to_string()
}

/// Caps on connections and event streams (503 beyond, and served again once the idle ones time out),
/// event ids that let a reconnecting client catch up, paged alerts, and a token with URL characters
/// that works from the URL once and then from an HttpOnly cookie.
#[test]
fn caps_resumable_events_paged_alerts_and_the_token_cookie() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let config = dir.path().join("feed.toml");
    std::fs::write(
        &config,
        "[feed]\nmax_connections = 6\nmax_event_streams = 2\nheader_timeout_s = 1.0\n",
    )
    .unwrap();
    let (_server, addr) = serve(&out, &db, &["--config", config.to_str().unwrap()]);

    // Event streams: ids on every event; a reconnect with Last-Event-ID gets what it missed first.
    let mut a = stream(&addr, None);
    let first = read_stream(&mut a, |s| {
        s.contains("event: orders") && s.contains("id: ")
    });
    let seen_id = last_id(&first);
    let mut b = stream(&addr, None);
    read_stream(&mut b, |s| s.contains("event: orders"));
    assert_eq!(
        raw_status(
            &addr,
            format!("GET /api/events HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes()
        ),
        503
    );
    drop(b);
    let id = open_ids(&addr)[0];
    let (status, _) = http(
        &addr,
        "POST",
        &format!("/api/orders/{id}/ack"),
        &[],
        Some(r#"{"at_ms": 1561990000000}"#),
    );
    assert_eq!(status, 200);
    let change = read_stream(&mut a, |s| s.contains("event: orders"));
    let change_id = last_id(&change);
    assert_ne!(change_id, seen_id);
    drop(a);
    let (again, resumed) = stream_when_free(&addr, Some(&seen_id), |s| s.contains("event: orders"));
    assert_eq!(
        resumed
            .lines()
            .find_map(|l| l.strip_prefix("id: "))
            .map(str::trim),
        Some(change_id.as_str()),
        "{resumed}"
    );
    drop(again);
    let (stale, _) = stream_when_free(&addr, Some("1-1"), |s| {
        s.contains("event: resync") && s.contains("event: orders")
    });
    drop(stale);

    // Connections: with the cap taken by idle sockets the next one is refused at once, and served
    // again once the idle ones run out of header time.
    std::thread::sleep(Duration::from_millis(300));
    let idle: Vec<TcpStream> = (0..6).map(|_| TcpStream::connect(&addr).unwrap()).collect();
    std::thread::sleep(Duration::from_millis(200));
    let t = Instant::now();
    assert_eq!(
        raw_status(
            &addr,
            format!("GET /api/orders HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes()
        ),
        503
    );
    assert!(
        t.elapsed() < Duration::from_secs(1),
        "refusal took {:?}",
        t.elapsed()
    );
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(http(&addr, "GET", "/api/orders", &[], None).0, 200);
    drop(idle);

    // Alerts: the latest page, then every alert by following `next` from the start.
    let total = std::fs::read_to_string(out.join("alerts.jsonl"))
        .unwrap()
        .lines()
        .count();
    assert!(total > 100);
    let (_, body) = http(&addr, "GET", "/api/alerts?limit=5", &[], None);
    let page: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(page["alerts"].as_array().unwrap().len(), 5);
    let (mut seen, mut url) = (0, "/api/alerts?since=0&limit=64".to_string());
    loop {
        let (status, body) = http(&addr, "GET", &url, &[], None);
        assert_eq!(status, 200, "{body}");
        let page: Value = serde_json::from_str(&body).unwrap();
        seen += page["alerts"].as_array().unwrap().len();
        match page["next"].as_u64() {
            Some(n) => url = format!("/api/alerts?limit=64&from={n}"),
            None => break,
        }
    }
    assert_eq!(seen, total);
    assert_eq!(http(&addr, "GET", "/api/alerts?limit=0", &[], None).0, 400);
    assert_eq!(
        http(&addr, "GET", "/api/alerts?since=soon", &[], None).0,
        400
    );

    // A token with '+', '/' and '=': from the URL (encoded, as the dashboard link has it), then the
    // cookie that first load set; never a wrong one.
    let token = "a+b/c==";
    let (_guarded, gaddr) = serve(&out, &db, &["--token", token]);
    let mut s = TcpStream::connect(&gaddr).unwrap();
    write!(
        s,
        "GET /?token=a%2Bb%2Fc%3D%3D HTTP/1.1\r\nHost: {gaddr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut page = String::new();
    let _ = s.read_to_string(&mut page);
    assert!(
        page.starts_with("HTTP/1.1 200"),
        "{}",
        &page[..page.len().min(200)]
    );
    let cookie = page
        .lines()
        .find_map(|l| {
            l.strip_prefix("set-cookie: ")
                .or_else(|| l.strip_prefix("Set-Cookie: "))
        })
        .expect("a cookie");
    assert!(
        cookie.contains("HttpOnly") && cookie.contains("SameSite=Strict"),
        "{cookie}"
    );
    let pair = cookie.split(';').next().unwrap();
    assert_eq!(
        http(&gaddr, "GET", "/api/orders", &[("Cookie", pair)], None).0,
        200
    );
    assert_eq!(
        http(
            &gaddr,
            "GET",
            "/api/orders",
            &[("Authorization", "Bearer a+b/c==")],
            None
        )
        .0,
        200
    );
    assert_eq!(
        http(
            &gaddr,
            "GET",
            "/api/orders",
            &[("Cookie", "haulmon_token=a+b/c")],
            None
        )
        .0,
        401
    );
    assert_eq!(
        http(&gaddr, "GET", "/api/orders?token=a+b/c==", &[], None).0,
        401
    );
}

/// The value of header `name` (lower case) in a head from [`http_full`].
fn header<'a>(head: &'a str, name: &str) -> Option<&'a str> {
    head.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(':'))
        .map(str::trim)
}

const CSP: &str = "default-src 'self'; frame-ancestors 'none'; script-src 'self'";

/// The headers every answer of the feed carries, and `Cache-Control: no-store` on the API's.
fn assert_guarded_head(what: &str, head: &str, api: bool) {
    assert_eq!(
        header(head, "content-security-policy"),
        Some(CSP),
        "{what}: {head}"
    );
    assert_eq!(header(head, "x-frame-options"), Some("deny"), "{what}");
    assert_eq!(
        header(head, "x-content-type-options"),
        Some("nosniff"),
        "{what}"
    );
    if api {
        assert_eq!(header(head, "cache-control"), Some("no-store"), "{what}");
    }
}

/// Every answer says that no other page may frame the feed, that only the feed's own files run and
/// style its pages (the dashboard has no inline script or style left), and not to sniff content types;
/// the API's answers are not to be stored; a 401 names the Bearer scheme. At 0bddbb9 none of these
/// headers was sent, the dashboard's script and styles were inline, and a 401 had no WWW-Authenticate.
#[test]
fn every_answer_forbids_framing_inline_script_and_caching() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (_server, addr) = serve(&out, &db, &[]);
    let (status, head, page) = http_full(&addr, "GET", "/", &[], None);
    assert_eq!(status, 200);
    assert_guarded_head("/", &head, false);
    assert!(page.contains(r#"<script src="/dashboard.js"></script>"#));
    assert!(page.contains(r#"<link rel="stylesheet" href="/dashboard.css">"#));
    // Two scripts, each a file of the feed's own with nothing inline: the vendored charts library and
    // the page's script (#36 added the first).
    assert!(page.contains(r#"<script src="/uplot.js"></script>"#));
    assert_eq!(
        page.matches("<script").count(),
        2,
        "two scripts, both files"
    );
    assert_eq!(
        page.matches("<script src=\"/").count(),
        page.matches("></script>").count(),
        "every script a file of the feed, with an empty body"
    );
    assert!(
        !page.contains("<style")
            && !page.contains("style=")
            && !page
                .split_whitespace()
                .any(|w| w.starts_with("on") && w.contains('=')),
        "no inline style or handler: {page}"
    );
    for (path, ty, has) in [
        (
            "/dashboard.js",
            "text/javascript; charset=utf-8",
            "EventSource",
        ),
        ("/dashboard.css", "text/css; charset=utf-8", "#map"),
        ("/favicon.svg", "image/svg+xml", "<svg"),
        ("/uplot.js", "text/javascript; charset=utf-8", "uPlot"),
        ("/uplot.css", "text/css; charset=utf-8", ".uplot"),
        ("/uplot.LICENSE.txt", "text/plain; charset=utf-8", "MIT"),
    ] {
        let (status, head, body) = http_full(&addr, "GET", path, &[], None);
        assert_eq!(status, 200, "{path}");
        assert_eq!(header(&head, "content-type"), Some(ty), "{path}");
        assert_guarded_head(path, &head, false);
        assert!(body.contains(has), "{path}");
    }
    for path in [
        "/api/orders",
        "/api/segments",
        "/api/segments.geojson",
        "/api/roads.geojson",
        "/api/alerts?limit=1",
        "/api/nothing-here",
    ] {
        let (status, head, _) = http_full(&addr, "GET", path, &[], None);
        assert!(status == 200 || path.ends_with("here"), "{path}: {status}");
        assert_guarded_head(path, &head, true);
    }
    // Refusals too: an action refused (400), a rebinding Host (403), an unknown page (404).
    let (status, head, _) = http_full(&addr, "POST", "/api/orders/1/ack", &[], Some("{}"));
    assert_eq!(status, 400);
    assert_guarded_head("400", &head, true);
    let (status, head, _) = http_full(&addr, "GET", "/nope", &[], None);
    assert_eq!(status, 404);
    assert_guarded_head("404", &head, false);
    let mut s = TcpStream::connect(&addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(b"GET / HTTP/1.1\r\nHost: evil.example\r\nConnection: close\r\n\r\n")
        .unwrap();
    let mut answer = String::new();
    let _ = s.read_to_string(&mut answer);
    let answer = answer.to_ascii_lowercase();
    assert!(answer.starts_with("http/1.1 403"), "{answer}");
    assert_guarded_head("403", &answer, false);
    // The server's own refusals, written before any route (505 here).
    let mut s = TcpStream::connect(&addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(format!("GET / HTTP/2.0\r\nHost: {addr}\r\n\r\n").as_bytes())
        .unwrap();
    let mut answer = String::new();
    let _ = s.read_to_string(&mut answer);
    let answer = answer.to_ascii_lowercase();
    assert!(answer.starts_with("http/1.1 505"), "{answer}");
    assert_guarded_head("505", &answer, true);

    // With a token: every 401 says which scheme would do.
    let (_guarded, gaddr) = serve(&out, &db, &["--token", "s3cret"]);
    for (path, headers) in [
        ("/", vec![]),
        ("/dashboard.js", vec![]),
        ("/api/orders", vec![("Authorization", "Bearer wrong")]),
        ("/api/orders?token=wrong", vec![]),
    ] {
        let (status, head, _) = http_full(&gaddr, "GET", path, &headers, None);
        assert_eq!(status, 401, "{path}");
        assert_eq!(header(&head, "www-authenticate"), Some("bearer"), "{path}");
        assert_guarded_head(path, &head, path.starts_with("/api/"));
    }
    let (status, head, _) = http_full(&gaddr, "GET", "/dashboard.js?token=s3cret", &[], None);
    assert_eq!(status, 200);
    assert_eq!(header(&head, "www-authenticate"), None);
}

/// Serve `page` to every request on `listener` for 60 s at most, or until `stop` is set.
fn serve_page(
    listener: std::net::TcpListener,
    page: String,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) {
    listener.set_nonblocking(true).unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while Instant::now() < deadline && !stop.load(std::sync::atomic::Ordering::Relaxed) {
        let Ok((mut s, _)) = listener.accept() else {
            std::thread::sleep(Duration::from_millis(20));
            continue;
        };
        let _ = s.set_nonblocking(false);
        let _ = s.set_read_timeout(Some(Duration::from_secs(2)));
        let mut head = Vec::new();
        let mut buf = [0u8; 4096];
        while !head.windows(4).any(|w| w == b"\r\n\r\n") {
            match s.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => head.extend_from_slice(&buf[..n]),
            }
        }
        let _ = write!(
            s,
            "HTTP/1.1 200 OK\r\nContent-Type: text/html\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{page}",
            page.len()
        );
    }
}

/// A page on another local origin frames the dashboard nearly invisibly, as the outside tester's did
/// (a 5 %-opacity frame got one click through to *acknowledge*): Chromium refuses to show the feed in
/// it, so there is nothing to click. At 0bddbb9 the frame held the whole dashboard.
#[test]
fn another_origin_cannot_frame_the_dashboard() {
    if !browser_available() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (_server, addr) = serve(&out, &db, &[]);
    let evil = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let evil_addr = evil.local_addr().unwrap();
    // The frame's load event fires for the dashboard and for the error page that replaces it alike.
    let page = format!(
        "<!doctype html><title>evil</title><iframe src=\"http://{addr}/\" width=\"900\" height=\"700\" \
         style=\"opacity:0.05\" onload=\"document.title='framed'\"></iframe>"
    );
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let serving = {
        let stop = stop.clone();
        std::thread::spawn(move || serve_page(evil, page, stop))
    };
    let browser = Browser::start();
    browser.go(&format!("http://{evil_addr}/"));
    wait_for("the frame to load", || {
        browser.run("return document.title") == json!("framed")
    });
    browser.call("POST", "/frame", json!({"id": 0}));
    let inside = browser.run(
        "return {orders: document.querySelectorAll('#orders').length, \
         buttons: document.querySelectorAll('button').length, url: location.href}",
    );
    browser.call("POST", "/frame/parent", json!({}));
    assert_eq!(
        inside["orders"],
        json!(0),
        "the dashboard showed in the frame: {inside}"
    );
    assert_eq!(inside["buttons"], json!(0), "{inside}");
    // Opened by itself, the dashboard works in the same browser.
    browser.go(&format!("http://{addr}/"));
    wait_for("the dashboard to list orders", || {
        browser
            .run("return document.querySelectorAll('#orders tr[data-id]').length")
            .as_i64()
            .unwrap_or(0)
            > 0
    });
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    serving.join().unwrap();
}

/// On the API, the name of who acted is one line of at most 64 characters: ESC, CR, LF and NUL are
/// refused with a 400 that says why, 64 two-byte characters are a name. A time before the order opened,
/// or a grading before its acknowledgement, is a 400 naming the order and both times; a field the action
/// does not know is a 400 too. At 0bddbb9 every control character went into the history, 33 two-byte
/// characters were refused (bytes were counted), and such times and unknown fields were taken.
/// (`haulmon orders ack|done`: tests/cli/orders.rs.)
#[test]
fn crew_names_and_times_are_checked_on_the_api() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (_server, addr) = serve(&out, &db, &[]);
    let ids = open_ids(&addr);
    let (id, other) = (ids[0], ids[1]);
    let action = |id: i64, what: &str, body: Value| {
        http(
            &addr,
            "POST",
            &format!("/api/orders/{id}/{what}"),
            &[],
            Some(&body.to_string()),
        )
    };
    let at = 1561990000000i64;
    for by in [
        "Ann\n2019-07-01T13:00:00Z  closed        forged by boss",
        "Ann\r",
        "\u{1b}[2J\u{1b}[31mAnn",
        "Ann\u{0}",
        "",
        "  ",
        &"x".repeat(65),
    ] {
        let (status, body) = action(id, "ack", json!({"at_ms": at, "by": by}));
        assert_eq!(status, 400, "{by:?}: {body}");
        assert!(body.contains("`by`"), "{body}");
    }
    let (_, body) = action(id, "ack", json!({"at_ms": at, "by": "Ann\u{1b}"}));
    assert!(body.contains("control characters"), "{body}");
    let (status, body) = action(id, "ack", json!({"at_ms": at, "who": "Ann"}));
    assert_eq!(status, 400, "{body}");
    assert!(body.contains("unknown field `who`"), "{body}");
    assert_eq!(order_state(&addr, id), "open");
    // 64 characters, 128 bytes: a name, kept trimmed.
    let name = "é".repeat(64);
    let (status, body) = action(id, "ack", json!({"at_ms": at, "by": format!(" {name} ")}));
    assert_eq!(status, 200, "{body}");
    let history = crate::common::ok(&haulmon(&[
        "orders",
        "--db",
        db.to_str().unwrap(),
        "history",
        &id.to_string(),
    ]));
    assert!(history.ends_with(&format!("by {name}\n")), "{history}");

    // Times: not before the opening, a grading not before the acknowledgement.
    let (status, body) = action(id, "done", json!({"at_ms": at - 1}));
    assert_eq!(status, 400, "{body}");
    assert!(
        body.contains(&format!("work order {id}"))
            && body.contains("before the order was acknowledged at 2019-07-01T14:06:40.000Z"),
        "{body}"
    );
    let (_, list) = http(&addr, "GET", "/api/orders", &[], None);
    let opened = serde_json::from_str::<Value>(&list)
        .unwrap()
        .as_array()
        .unwrap()
        .iter()
        .find(|o| o["id"] == other)
        .unwrap()["opened_ms"]
        .as_i64()
        .unwrap();
    for what in ["ack", "done"] {
        let (status, body) = action(other, what, json!({"at_ms": opened - 1}));
        assert_eq!(status, 400, "{body}");
        assert!(
            body.contains("before the order opened at 2019-07-01T"),
            "{body}"
        );
    }
    assert_eq!(order_state(&addr, other), "open");
    let (status, body) = action(other, "ack", json!({"at_ms": opened}));
    assert_eq!(status, 200, "the opening time itself is not before: {body}");
    let (status, body) = action(id, "done", json!({"at_ms": at}));
    assert_eq!(status, 200, "nor the acknowledgement's: {body}");
}

/// A body that cannot be decoded (a broken chunked encoding) is a 400, not the 413 of a body over
/// the limit, which stays 413 however it arrives. At 0bddbb9 every body read error was 413.
#[test]
fn a_body_that_cannot_be_decoded_is_a_bad_request() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (_server, addr) = serve(&out, &db, &[]);
    let id = open_ids(&addr)[0];
    let head = format!(
        "POST /api/orders/{id}/ack HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n"
    );
    for broken in ["zz\r\nabc\r\n0\r\n\r\n", "3\r\nabcdef\r\n0\r\n\r\n"] {
        let request = format!("{head}{broken}");
        assert_eq!(raw_status(&addr, request.as_bytes()), 400, "{broken:?}");
    }
    let chunk = "x".repeat(8000);
    let big: String = (0..3)
        .map(|_| format!("{:x}\r\n{chunk}\r\n", chunk.len()))
        .collect();
    assert_eq!(
        raw_status(&addr, format!("{head}{big}0\r\n\r\n").as_bytes()),
        413
    );
    assert_eq!(order_state(&addr, id), "open");
    let body = r#"{"at_ms": 1561990000000}"#;
    let good = format!("{head}{:x}\r\n{body}\r\n0\r\n\r\n", body.len());
    assert_eq!(raw_status(&addr, good.as_bytes()), 200);
}

/// SIGTERM while clients hold connections that sent nothing, half a request line, or sit idle after a
/// request: the server ends at once, within the documented 5 s. At 0bddbb9 the first-line read did not
/// watch the stop, and the stop waited 6 s for such a connection.
#[test]
fn a_stop_is_not_held_up_by_silent_connections() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (mut server, addr) = serve(&out, &db, &[]);
    let silent: Vec<TcpStream> = (0..3).map(|_| TcpStream::connect(&addr).unwrap()).collect();
    let mut half = TcpStream::connect(&addr).unwrap();
    half.write_all(b"GET /api/ord").unwrap();
    let mut idle = TcpStream::connect(&addr).unwrap();
    idle.set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    write!(idle, "GET /api/segments HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
    let mut answer = [0u8; 16];
    idle.read_exact(&mut answer).unwrap();
    assert!(answer.starts_with(b"HTTP/1.1 200"));
    std::thread::sleep(Duration::from_millis(300));
    let t = Instant::now();
    let pid = server.0.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    let status = loop {
        if let Some(status) = server.0.try_wait().unwrap() {
            break status;
        }
        assert!(
            t.elapsed() < Duration::from_secs(15),
            "still running after a SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let took = t.elapsed();
    assert!(status.success(), "{status}");
    assert!(took < Duration::from_secs(2), "the stop took {took:?}");
    drop((silent, half, idle));
}

/// Only SIGINT and SIGTERM stop `serve`, as for the daemon: found from outside, SIGHUP, SIGUSR1 and
/// SIGALRM killed it (129, 138, 142). Each signal of the daemon's list goes to it; it still answers, and
/// SIGTERM stops it with exit 0.
#[test]
fn signals_other_than_int_and_term_leave_serve_running() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (mut server, addr) = serve(&out, &db, &[]);
    let pid = server.0.id().to_string();
    let kill = |name: &str| {
        assert!(Command::new("kill")
            .args(["-s", name, &pid])
            .status()
            .unwrap()
            .success());
    };
    for name in [
        "HUP", "USR1", "USR2", "ALRM", "QUIT", "TSTP", "TTIN", "TTOU", "PROF", "VTALRM", "URG",
        "WINCH", "PIPE", "CHLD", "CONT",
    ] {
        kill(name);
        std::thread::sleep(Duration::from_millis(50));
        assert!(
            server.0.try_wait().unwrap().is_none(),
            "SIG{name} ended serve"
        );
        assert_eq!(
            http(&addr, "GET", "/api/segments", &[], None).0,
            200,
            "after SIG{name}"
        );
    }
    kill("TERM");
    let t = Instant::now();
    let status = loop {
        if let Some(status) = server.0.try_wait().unwrap() {
            break status;
        }
        assert!(
            t.elapsed() < Duration::from_secs(15),
            "still running after a SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status}");
}

/// A token that is empty or only whitespace is no token: off loopback `serve` refuses to start as
/// without one (from --token, HAULMON_FEED_TOKEN or feed.token). At 0bddbb9 `--token " "` started on
/// 0.0.0.0 and `?token=+` opened every route.
#[test]
fn a_blank_token_is_no_token() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let config = dir.path().join("blank.toml");
    std::fs::write(&config, "[feed]\ntoken = \" \\t \"\n").unwrap();
    let base = [
        "serve",
        "--out",
        out.to_str().unwrap(),
        "--orders",
        db.to_str().unwrap(),
        "--bind",
        "0.0.0.0:0",
    ];
    let run = |extra: &[&str], env: Option<&str>| {
        let mut c = crate::common::command();
        c.args(base).args(extra).env_remove("HAULMON_FEED_TOKEN");
        if let Some(t) = env {
            c.env("HAULMON_FEED_TOKEN", t);
        }
        // A bug would start a server: bounded by a timeout, not left running.
        let mut child = c
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let t = Instant::now();
        while child.try_wait().unwrap().is_none() && t.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = child.kill();
        child.wait_with_output().unwrap()
    };
    for (extra, env) in [
        (&["--token", " "][..], None),
        (&["--token", "\t \n"][..], None),
        (&[][..], Some("   ")),
        (&["--config", config.to_str().unwrap()][..], None),
    ] {
        let o = run(extra, env);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains("give a token"),
            "{extra:?} {env:?}: {} / {err}",
            String::from_utf8_lossy(&o.stdout)
        );
    }
}

/// The server's resident memory (VmRSS of /proc/PID/status), MB.
fn rss_mb(pid: u32) -> f64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let kb: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap();
    kb / 1024.0
}

/// The highest RSS over `for_`, sampled every 100 ms, with `meanwhile` run between samples.
fn peak_rss_mb(pid: u32, for_: Duration, mut meanwhile: impl FnMut()) -> f64 {
    let (t, mut peak) = (Instant::now(), 0.0f64);
    while t.elapsed() < for_ {
        peak = peak.max(rss_mb(pid));
        meanwhile();
        std::thread::sleep(Duration::from_millis(100));
    }
    peak
}

/// Append `n` alerts (copies of the replay's own lines, about 400 bytes each) to the folder's
/// alerts.jsonl, which `serve` follows.
fn append_alerts(out: &Path, n: usize) {
    let log = out.join("alerts.jsonl");
    let sample: Vec<String> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(|l| format!("{l}\n"))
        .collect();
    let mut f = std::fs::OpenOptions::new().append(true).open(&log).unwrap();
    let text: String = (0..n).map(|i| sample[i % sample.len()].as_str()).collect();
    f.write_all(text.as_bytes()).unwrap();
}

/// A fresh event stream, read to its first event (the order list), and that event's id: the epoch
/// and the number of the newest event the feed had published.
fn fresh_stream(addr: &str) -> (TcpStream, String, u64) {
    let mut s = stream(addr, None);
    let seen = read_stream(&mut s, |s| s.contains("event: orders"));
    // The list is a fresh stream's first event, its id line before its `event:` line.
    let id = seen.lines().find_map(|l| l.strip_prefix("id: ")).unwrap();
    let (epoch, n) = id.trim().split_once('-').unwrap();
    (s, epoch.to_string(), n.parse().unwrap())
}

/// Append `n` alerts and wait until the feed has published them; returns the newest event then. One
/// stream, opened before the append, sees each event as it is published, and the wait ends the moment
/// the last alert's id comes (a deadline only ends it if they never come). A stream that falls behind
/// by more than the history is told `resync`: a fresh stream's first id then says where the feed is.
/// Before, a new stream every 200 ms asked for the newest event, for 15 s at most; and `serve` took
/// the point from which alerts.jsonl is news in its watcher's thread, so that alerts appended before
/// that thread first ran (under load) were history and never published, and the wait ran out (fixed
/// in crates/feed: `serve` takes that point before it gives its address).
fn hold_alerts(out: &Path, addr: &str, n: u64) -> (String, u64) {
    let (mut s, epoch, before) = fresh_stream(addr);
    append_alerts(out, n as usize);
    let last = before + n;
    let deadline = Instant::now() + Duration::from_secs(120);
    let (mut line, mut buf, mut newest) = (Vec::new(), [0u8; 65536], before);
    loop {
        assert!(
            Instant::now() < deadline,
            "the feed published up to event {newest}, not {last}"
        );
        let k = match s.read(&mut buf) {
            Ok(0) => panic!("the stream ended at event {newest}"),
            Ok(k) => k,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                continue
            }
            Err(e) => panic!("{e}"),
        };
        for &b in &buf[..k] {
            if b != b'\n' {
                // Only `id:` and `event:` lines matter; an alert's data line need not be kept whole.
                if line.len() < 256 {
                    line.push(b);
                }
                continue;
            }
            let text = String::from_utf8_lossy(&line).into_owned();
            line.clear();
            if let Some((e, k)) = text.strip_prefix("id: ").and_then(|i| i.split_once('-')) {
                if e == epoch {
                    newest = newest.max(k.trim().parse().unwrap());
                }
            } else if text == "event: resync" {
                let (fresh, _, now) = fresh_stream(addr);
                newest = newest.max(now);
                s = fresh;
                break;
            }
        }
        if newest >= last {
            return (epoch, newest);
        }
    }
}

/// 200 event streams resume (Last-Event-ID) from the oldest of 10,000 held alerts and never read: the
/// server grows by less than 100 MB over the idle server's (the history is held once; each stream holds
/// a cursor into it and what its socket buffers). At 0bddbb9 each stream got its own copy of the history
/// (about 5 MB) and the server grew by about a GB.
#[test]
fn streams_that_resume_and_never_read_share_the_history() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let config = dir.path().join("feed.toml");
    std::fs::write(&config, "[feed]\nevent_history = 10000\n").unwrap();
    let (server, addr) = serve(&out, &db, &["--config", config.to_str().unwrap()]);
    let pid = server.0.id();
    let (epoch, last) = hold_alerts(&out, &addr, 10_000);
    std::thread::sleep(Duration::from_millis(300));
    let idle = rss_mb(pid);
    let before_oldest = format!("{epoch}-{}", last - 10_000);
    let mut streams: Vec<TcpStream> = (0..200)
        .map(|_| stream(&addr, Some(&before_oldest)))
        .collect();
    let peak = peak_rss_mb(pid, Duration::from_secs(4), || {});
    // Each was served from the history: its first event is the oldest held.
    let oldest = format!("id: {epoch}-{}", last - 9_999);
    for s in &mut streams {
        let seen = read_stream(s, |seen| seen.contains("id: "));
        assert!(seen.starts_with("HTTP/1.1 200"), "{seen:.200}");
        assert!(seen.contains(&oldest), "{seen:.400}");
    }
    assert!(
        peak - idle < 100.0,
        "200 resumed streams that never read took the server from {idle:.1} MB to {peak:.1} MB"
    );
}

/// 100 event streams read about 4 KB/s each while a burst of 5,000 alerts (a replay writing its log)
/// and then about 200 a second arrive: they fall thousands of events behind, the server grows by less
/// than 100 MB over the idle server's, and none is closed (each write makes progress within
/// feed.write_timeout_s). At 0bddbb9 a stream that fell 1,024 events behind got a copy of every held
/// event it had not sent (+315 MB measured).
#[test]
fn slow_streams_share_the_history() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (server, addr) = serve(&out, &db, &[]);
    let pid = server.0.id();
    let mut streams: Vec<TcpStream> = (0..100).map(|_| stream(&addr, None)).collect();
    for s in &mut streams {
        read_stream(s, |seen| seen.contains("event: orders"));
        s.set_nonblocking(true).unwrap();
    }
    std::thread::sleep(Duration::from_millis(300));
    let idle = rss_mb(pid);
    append_alerts(&out, 5_000);
    let (t, mut next_second, mut read, mut closed) = (Instant::now(), 1, 0usize, 0usize);
    let (mut next_read, mut buf) = (t, [0u8; 1024]);
    let peak = peak_rss_mb(pid, Duration::from_secs(10), || {
        // 1 KB per stream every 250 ms (the samples come every 100 ms).
        if Instant::now() >= next_read {
            next_read += Duration::from_millis(250);
            for s in &mut streams {
                match s.read(&mut buf) {
                    Ok(0) => closed += 1,
                    Ok(n) => read += n,
                    Err(e) => assert_eq!(e.kind(), std::io::ErrorKind::WouldBlock, "{e}"),
                }
            }
        }
        if t.elapsed() >= Duration::from_secs(next_second) {
            append_alerts(&out, 200);
            next_second += 1;
        }
    });
    assert_eq!(closed, 0, "slow streams were closed");
    assert!(read > 100 * 20_000, "the streams read only {read} bytes");
    assert!(
        peak - idle < 100.0,
        "100 slow streams took the server from {idle:.1} MB to {peak:.1} MB"
    );
}

/// Send `request` `times` times on a new connection without reading any answer: as much as the socket
/// takes at once (a client that pipelines and never reads).
fn pipeline_unread(addr: &str, request: &str, times: usize) -> TcpStream {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_write_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let _ = s.write_all(request.repeat(times).as_bytes());
    s
}

/// A new request until one gets 200 (a 503 means the connection cap is still taken), within `within`;
/// returns how long it took.
fn served_again_within(addr: &str, within: Duration) -> Duration {
    let t = Instant::now();
    let ask =
        format!("GET /api/roads.geojson HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    loop {
        let status = raw_status(addr, ask.as_bytes());
        if status == 200 {
            return t.elapsed();
        }
        assert_eq!(status, 503);
        assert!(
            t.elapsed() < within,
            "still refused after {:?}: the clients that do not read hold the connection cap",
            t.elapsed()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Clients that do not read give their slots back. With `max_connections = 4` taken by three clients
/// that pipeline large requests and never read, and an event stream that never reads its 10,000
/// missed events, a new client gets 503; within write_timeout_s (2 s) and a margin it gets 200, and the
/// stream has been closed (its socket ends once read). Clients that pipeline small requests and never
/// read (the answers fit the socket buffers, so no write waits) are closed after max_pipelined answers,
/// long before the header timeout (30 s here). At 0bddbb9 every one of them held its slot for good.
#[test]
fn clients_that_do_not_read_give_their_slots_back() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let config = dir.path().join("feed.toml");
    std::fs::write(
        &config,
        "[feed]\nmax_connections = 4\nwrite_timeout_s = 2.0\nheader_timeout_s = 30.0\n\
         max_pipelined = 32\n",
    )
    .unwrap();
    let (_server, addr) = serve(&out, &db, &["--config", config.to_str().unwrap()]);
    let (epoch, last) = hold_alerts(&out, &addr, 10_000);
    std::thread::sleep(Duration::from_millis(300));

    // Writes that wait: about 2 MB of alerts per answer, and an event stream with all 10,000 to send.
    let large = format!("GET /api/alerts?since=0&limit=5000 HTTP/1.1\r\nHost: {addr}\r\n\r\n");
    let unread: Vec<TcpStream> = (0..3).map(|_| pipeline_unread(&addr, &large, 50)).collect();
    let mut sse = stream(&addr, Some(&format!("{epoch}-{}", last - 10_000)));
    std::thread::sleep(Duration::from_millis(200));
    assert_eq!(
        raw_status(
            &addr,
            format!("GET /api/roads.geojson HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes()
        ),
        503
    );
    let took = served_again_within(&addr, Duration::from_secs(8));
    assert!(took > Duration::from_millis(1000), "freed after {took:?}");
    // The stream was closed: what it had sent, then the end.
    let (t, mut buf, mut total) = (Instant::now(), vec![0u8; 1 << 16], 0usize);
    loop {
        match sse.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => total += n,
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => break,
            Err(_) => {}
        }
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "the unread stream is still open after {total} bytes"
        );
    }
    drop(unread);

    // Small answers: they all fit the socket buffers, nothing waits to be written, and the client sends
    // no more; only the pipelining bound frees these slots before the 30 s header timeout.
    let small = format!("GET /api/roads.geojson HTTP/1.1\r\nHost: {addr}\r\n\r\n");
    let unread: Vec<TcpStream> = (0..4)
        .map(|_| pipeline_unread(&addr, &small, 100))
        .collect();
    served_again_within(&addr, Duration::from_secs(5));
    drop(unread);
}

/// `GET /api/fatigue` (issue #35): each truck's frame damage to date and the segments using up frames
/// fastest, with the curve they are on, equal to summary.json's figures; a new summary in the folder
/// (a replay again, here with frame fatigue off) is served within a look of the folder; a repeated or
/// unknown parameter is 400.
#[test]
fn the_feed_serves_frame_fatigue_as_the_summary_has_it() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (_server, addr) = serve(&out, &db, &[]);
    let (status, body) = http(&addr, "GET", "/api/fatigue", &[], None);
    assert_eq!(status, 200, "{body}");
    let got: Value = serde_json::from_str(&body).unwrap();
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let fleet = &summary["frame_fatigue"];
    assert_eq!(
        (&got["available"], &got["reason"]),
        (&json!(true), &Value::Null)
    );
    for k in [
        "slope_m",
        "reference_range_kpa",
        "reference_cycles",
        "min_range_kpa",
    ] {
        assert_eq!(got["curve"][k], fleet[k], "{k}");
    }
    for k in [
        "damage_to_date",
        "on_segments",
        "off_segments",
        "sequence_ends",
        "spikes_left_out",
        "segments_ranked",
        "min_passes",
    ] {
        assert_eq!(got["fleet"][k], fleet[k], "{k}");
    }
    let trucks = summary["trucks"].as_array().unwrap();
    let served = got["trucks"].as_array().unwrap();
    assert_eq!(served.len(), trucks.len());
    assert!(!trucks.is_empty());
    for (s, t) in served.iter().zip(trucks) {
        for k in ["truck", "model", "last_sample"] {
            assert_eq!(s[k], t[k], "{k}");
        }
        for k in ["damage_to_date", "rack", "pitch", "roll", "cycles"] {
            assert_eq!(s[k], t["frame_fatigue"][k], "{}: {k}", t["truck"]);
        }
        assert!(s["damage_to_date"].as_f64().unwrap() > 0.0, "{s}");
    }
    let ranked = summary["frame_fatigue_segments"].as_array().unwrap();
    assert!(!ranked.is_empty());
    assert_eq!(got["segments"].as_array().unwrap(), ranked);
    let per_pass: Vec<f64> = ranked
        .iter()
        .map(|s| s["damage_per_pass"].as_f64().unwrap())
        .collect();
    assert!(per_pass.windows(2).all(|w| w[0] >= w[1]), "{per_pass:?}");
    for path in ["/api/fatigue?truck=HT201", "/api/fatigue?token=a&token=a"] {
        assert_eq!(http(&addr, "GET", path, &[], None).0, 400, "{path}");
    }

    // A new summary, with frame fatigue off: served once the watcher has looked (once a second).
    let mut off = summary.clone();
    off["frame_fatigue"] = Value::Null;
    off["frame_fatigue_segments"] = json!([]);
    for t in off["trucks"].as_array_mut().unwrap() {
        t["frame_fatigue"] = Value::Null;
    }
    let tmp = out.join("summary.json.tmp");
    std::fs::write(&tmp, off.to_string()).unwrap();
    std::fs::rename(&tmp, out.join("summary.json")).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let got: Value =
            serde_json::from_str(&http(&addr, "GET", "/api/fatigue", &[], None).1).unwrap();
        if got["available"] == json!(false) {
            assert_eq!(got["reason"], "frame_fatigue.enabled = false");
            assert_eq!((&got["trucks"], &got["segments"]), (&json!([]), &json!([])));
            break;
        }
        assert!(Instant::now() < deadline, "still {got}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The series routes (#36): a truck's and a segment's buckets from minutes.jsonl, with every
/// parameter checked (400 naming it), a truck or segment without minutes 404; a line a writer is
/// still writing is taken once it is whole; a minutes.jsonl written anew (a replay run again into the
/// folder) is read anew.
#[test]
fn the_series_routes_answer_from_minutes_jsonl_and_refuse_bad_parameters() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (_server, addr) = serve(&out, &db, &[]);
    let get = |path: &str| {
        let (status, body) = http(&addr, "GET", path, &[], None);
        (
            status,
            serde_json::from_str::<Value>(&body).unwrap_or(Value::Null),
        )
    };
    let text = std::fs::read_to_string(out.join("minutes.jsonl")).unwrap();
    let ht101: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|v| v["truck"] == "HT101")
        .collect();
    let (status, a) = get("/api/series/truck?truck=HT101&buckets=5000");
    assert_eq!(status, 200, "{a}");
    // One bucket a minute: the file's minutes as they are.
    assert_eq!(a["bucket_ms"], 60_000);
    assert_eq!(a["minutes"], ht101.len());
    assert_eq!(a["t"].as_array().unwrap().len(), ht101.len());
    for (k, m) in ht101.iter().enumerate() {
        assert_eq!(a["t"][k], m["minute_ms"]);
        assert_eq!(a["samples"][k], m["samples"]);
        assert_eq!(a["roll_min_kpa"][k].as_f64(), m["min_kpa"][2].as_f64());
        assert_eq!(a["dfc_max"][k].as_f64(), m["dfc_max"].as_f64());
    }
    let (status, s) = get("/api/series/segment?segment=47&buckets=10");
    assert_eq!(status, 200, "{s}");
    assert!(s["t"].as_array().unwrap().len() <= 10);
    let passes: u64 = s["passes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_u64().unwrap())
        .sum();
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("segments.json")).unwrap()).unwrap();
    let seg47 = report
        .as_array()
        .unwrap()
        .iter()
        .find(|r| r["segment"] == 47)
        .unwrap();
    assert_eq!(
        passes,
        seg47["passes"].as_u64().unwrap(),
        "passes as the segment report counts them"
    );
    assert_eq!(s["gradings"], json!([]));
    assert_eq!(s["last_grading"], Value::Null);

    for (path, status, says) in [
        ("/api/series/truck", 400, "`truck` is needed"),
        ("/api/series/truck?truck=HT101&buckets=+5", 400, "`buckets`"),
        (
            "/api/series/truck?truck=HT101&from_ms=+1561982640000",
            400,
            "`from_ms`",
        ),
        ("/api/series/truck?truck=HT101&buckets=0", 400, "`buckets`"),
        (
            "/api/series/truck?truck=HT101&buckets=5001",
            400,
            "`buckets`",
        ),
        (
            "/api/series/truck?truck=HT101&buckets=1e3",
            400,
            "`buckets`",
        ),
        (
            "/api/series/truck?truck=HT101&from_ms=soon",
            400,
            "`from_ms`",
        ),
        (
            "/api/series/truck?truck=HT101&from_ms=99999999999999999",
            400,
            "`from_ms`",
        ),
        (
            "/api/series/truck?truck=HT101&from_ms=2000&to_ms=1000",
            400,
            "after",
        ),
        ("/api/series/truck?truck=HT101&span_ms=5", 400, "`span_ms`"),
        (
            "/api/series/truck?truck=HT101&span_ms=60000&from_ms=0",
            400,
            "not both",
        ),
        (
            "/api/series/truck?truck=HT101&truck=HT102",
            400,
            "more than once",
        ),
        (
            "/api/series/truck?truck=HT101&segment=4",
            400,
            "unknown parameter",
        ),
        ("/api/series/segment?segment=-1", 400, "segment number"),
        ("/api/series/segment?segment=+47", 400, "segment number"),
    ] {
        let (got, body) = get(path);
        assert_eq!(got, status, "{path}: {body}");
        assert!(
            body["error"].as_str().unwrap().contains(says),
            "{path}: {body}"
        );
    }

    // A truck or segment without minutes: empty columns (the page says so; a 404 would be a console
    // error on a folder of an older replay).
    let (status, none) = get("/api/series/truck?truck=HT999");
    assert_eq!(
        (status, none["minutes"].clone(), none["t"].clone()),
        (200, json!(0), json!([]))
    );
    let (status, none) = get("/api/series/segment?segment=99999");
    assert_eq!((status, none["minutes"].clone()), (200, json!(0)));

    // Buckets on whole minutes whatever the range's ends (found from outside: span_ms=90000 drew a
    // minute 30 s early); the minute a range begins in is in it.
    let minutes = |a: &Value| -> Vec<i64> {
        a["t"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t.as_i64().unwrap())
            .collect()
    };
    let last = ht101.last().unwrap()["minute_ms"].as_i64().unwrap();
    for q in [
        "span_ms=90000".to_string(),
        "span_ms=60001&buckets=1".to_string(),
        format!("span_ms=7200000&to_ms={}", last + 123),
        format!("from_ms={}&to_ms={}", last - 600_000 + 500, last + 500),
    ] {
        let (status, a) = get(&format!("/api/series/truck?truck=HT101&{q}"));
        assert_eq!(status, 200, "{q}: {a}");
        assert_eq!(a["bucket_ms"].as_i64().unwrap() % 60_000, 0, "{q}: {a}");
        assert_eq!(a["from_ms"].as_i64().unwrap() % 60_000, 0, "{q}: {a}");
        assert!(minutes(&a).iter().all(|t| t % 60_000 == 0), "{q}: {a}");
        let ts = minutes(&a);
        let width = a["bucket_ms"].as_i64().unwrap();
        assert!(
            *ts.last().unwrap() + width > last,
            "{q}: the last minute is in: {a}"
        );
    }
    let (_, a) = get(&format!(
        "/api/series/truck?truck=HT101&from_ms={}&to_ms={}&buckets=5000",
        last - 600_000 + 500,
        last + 500
    ));
    assert_eq!(minutes(&a).first(), Some(&(last - 600_000)), "{a}");
    // A span longer than the log is as long as asked, not cut to the log (found from outside: 30
    // days gave 3-minute buckets).
    let (_, a) = get("/api/series/truck?truck=HT101&span_ms=2592000000&buckets=600");
    assert_eq!(a["bucket_ms"], 72 * 60_000);
    assert_eq!(
        a["to_ms"].as_i64().unwrap() - a["from_ms"].as_i64().unwrap(),
        2_592_000_000
    );

    // A line with values beyond any truck's (1e308 would read as infinite and blank its bucket) is
    // left out, and the bucket's maximum is the other minutes'.
    let path = out.join("minutes.jsonl");
    let mut huge = ht101[0].clone();
    huge["truck"] = json!("HT555");
    huge["max_kpa"] = json!([1e308, 1e307, 1.7e308]);
    let mut second = ht101[1].clone();
    second["truck"] = json!("HT555");
    std::fs::OpenOptions::new()
        .append(true)
        .open(&path)
        .unwrap()
        .write_all(format!("{huge}\n{second}\n").as_bytes())
        .unwrap();
    let (_, a) = get("/api/series/truck?truck=HT555&buckets=1");
    assert_eq!(a["minutes"], 1, "{a}");
    assert_eq!(a["rack_max_kpa"][0].as_f64(), second["max_kpa"][0].as_f64());

    // Half a line, then its end: taken once whole.
    let mut line = text.lines().next().unwrap().replace("HT101", "HT777");
    let rest = line.split_off(40);
    let append = |bytes: &[u8]| {
        std::fs::OpenOptions::new()
            .append(true)
            .open(&path)
            .unwrap()
            .write_all(bytes)
            .unwrap()
    };
    append(line.as_bytes());
    assert_eq!(get("/api/series/truck?truck=HT777").1["minutes"], 0);
    append(format!("{rest}\n").as_bytes());
    assert_eq!(get("/api/series/truck?truck=HT777").1["minutes"], 1);

    // Written anew in place, longer than before (a replay run again into the folder: found from
    // outside, the feed read on from its old offset), then replaced by a file of the same size:
    // read anew each time.
    let renamed = text.replace("\"HT101\"", "\"HT606\"");
    std::fs::write(&path, format!("{renamed}{renamed}")).unwrap();
    assert_eq!(get("/api/series/truck?truck=HT101").1["minutes"], 0);
    assert_eq!(get("/api/series/truck?truck=HT777").1["minutes"], 0);
    assert_eq!(
        get("/api/series/truck?truck=HT606").1["minutes"],
        ht101.len()
    );
    let same_size = format!("{renamed}{renamed}").replace("\"HT606\"", "\"HT707\"");
    let moved = out.join("minutes.new");
    std::fs::write(&moved, &same_size).unwrap();
    std::fs::rename(&moved, &path).unwrap();
    assert_eq!(get("/api/series/truck?truck=HT606").1["minutes"], 0);
    assert_eq!(
        get("/api/series/truck?truck=HT707").1["minutes"],
        ht101.len()
    );
    // Written anew shorter: read anew.
    std::fs::write(&path, text.lines().next().unwrap().to_string() + "\n").unwrap();
    let (status, a) = get("/api/series/truck?truck=HT101");
    assert_eq!((status, a["minutes"].clone()), (200, json!(1)));
    assert_eq!(get("/api/series/truck?truck=HT707").1["minutes"], 0);
}

/// A replay run again into the folder `serve` follows rewrites alerts.jsonl in place: the stream
/// carries the new file's alerts, each whole (found from outside on #36: after a shorter replay and a
/// longer one, the stream sent half a line, which the page threw on, and never the alerts before the
/// old offset).
#[test]
fn a_replay_run_again_into_the_folder_streams_its_alerts_whole() {
    let dir = tempfile::tempdir().unwrap();
    let (out, db) = prepared(dir.path());
    let (_server, addr) = serve(&out, &db, &[]);
    let mut s = stream(&addr, None);
    let mut seen = String::new();
    // Read on until `done` holds of what the stream sent so far.
    let mut read_until = |seen: &mut String, done: &dyn Fn(&str) -> bool| {
        let deadline = Instant::now() + Duration::from_secs(20);
        let mut buf = [0u8; 65536];
        while !done(seen) {
            assert!(Instant::now() < deadline, "the stream stopped short");
            if let Ok(n) = s.read(&mut buf) {
                assert!(n > 0, "the stream closed");
                seen.push_str(&String::from_utf8_lossy(&buf[..n]));
            }
        }
    };
    read_until(&mut seen, &|seen| dechunk(seen).contains("event: orders"));
    let config = dir.path().join("c.toml");
    let logs = sample_logs(".csv");
    let ids_of = |out: &Path| -> BTreeSet<String> {
        std::fs::read_to_string(out.join("alerts.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                serde_json::from_str::<Value>(l).unwrap()["id"]
                    .as_str()
                    .unwrap()
                    .to_string()
            })
            .collect()
    };
    // A shorter file first (its alerts are the news), then the longer one again.
    for files in [&logs[..1], &logs[..]] {
        replay_to(files, &config, &out, None);
        let ids = ids_of(&out);
        let before = event_data(&seen, "alert").len();
        read_until(&mut seen, &|seen| {
            let news: BTreeSet<String> = event_data(seen, "alert")[before..]
                .iter()
                .filter_map(|d| serde_json::from_str::<Value>(d).ok())
                .filter_map(|v| v["id"].as_str().map(str::to_string))
                .collect();
            ids.iter().all(|id| news.contains(id))
        });
    }
    for data in event_data(&seen, "alert") {
        let v: Value = serde_json::from_str(&data)
            .unwrap_or_else(|e| panic!("an alert event that is not JSON ({e}): {data}"));
        assert!(v["id"].is_string(), "{data}");
    }
}

/// The body of a chunked HTTP answer as read so far (its head dropped, its chunks joined; a chunk
/// not read whole yet is left out).
fn dechunk(seen: &str) -> String {
    let Some(start) = seen.find("\r\n\r\n") else {
        return String::new();
    };
    let (mut rest, mut body) = (&seen[start + 4..], String::new());
    while let Some(eol) = rest.find("\r\n") {
        let Ok(n) = usize::from_str_radix(rest[..eol].trim(), 16) else {
            break;
        };
        let from = eol + 2;
        if rest.len() < from + n + 2 {
            break;
        }
        body.push_str(&rest[from..from + n]);
        rest = &rest[from + n + 2..];
    }
    body
}

/// The `data:` of each `event: KIND` of a stream as read so far.
fn event_data(seen: &str, kind: &str) -> Vec<String> {
    let mut out = Vec::new();
    let body = dechunk(seen);
    let mut lines = body.lines();
    while let Some(l) = lines.next() {
        if l == format!("event: {kind}") {
            if let Some(d) = lines.next().and_then(|d| d.strip_prefix("data: ")) {
                out.push(d.to_string());
            }
        }
    }
    out
}
