//! `haulmon serve`: the grader feed over HTTP for a replay's outputs and a work-order database — a JSON
//! API, Server-Sent Events for alerts and work orders, GeoJSON of the segments and a small dashboard.
//!
//! Localhost by default. Binding any other address requires a token, and then every request must carry
//! it (`Authorization: Bearer TOKEN`, or `?token=TOKEN` for the browser's EventSource, which cannot set
//! headers). One thread per request (tiny_http); each event stream polls the work-order database and the
//! alerts file twice a second and sends what changed.
//!
//! API: `GET /` dashboard; `GET /api/segments` (segments.json), `GET /api/segments.geojson`,
//! `GET /api/alerts` (alerts.jsonl as an array), `GET /api/orders` (all orders), `POST
//! /api/orders/ID/ack`, `POST /api/orders/ID/done` (body optional `{"at_ms": T}`; default now),
//! `GET /api/events` (SSE: `orders` with the full list whenever it changes, `alert` per new alert line).

use std::io::{Read, Write};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use tiny_http::{Header, Method, Request, Response, Server};

use haulmon_engine::orders::Store;

pub const DASHBOARD_HTML: &str = include_str!("dashboard.html");

#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// A `haulmon replay` output folder (segments.json, segments.geojson, alerts.jsonl).
    pub out_dir: PathBuf,
    pub orders_db: PathBuf,
    pub bind: SocketAddr,
    pub token: Option<String>,
}

/// Why the feed cannot start or answer.
#[derive(Debug, thiserror::Error)]
pub enum FeedError {
    #[error(
        "--bind {0} is not a loopback address: give --token so that only holders of it can read and \
         change work orders"
    )]
    NeedsToken(SocketAddr),
    #[error("{}: no segments.json (give a `haulmon replay` output folder)", .0.display())]
    NotAReplayFolder(PathBuf),
    #[error("cannot listen on {addr}: {source}")]
    Listen {
        addr: SocketAddr,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    #[error("the server has no IP address")]
    NoAddress,
    #[error("{}: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Orders(#[from] haulmon_engine::orders::OrderError),
}

/// The token rule: loopback needs none; any other address needs one.
pub fn check_bind(bind: &SocketAddr, token: &Option<String>) -> Result<(), FeedError> {
    if !bind.ip().is_loopback() && token.as_deref().is_none_or(str::is_empty) {
        return Err(FeedError::NeedsToken(*bind));
    }
    Ok(())
}

fn header(name: &str, value: &str) -> Header {
    Header::from_bytes(name.as_bytes(), value.as_bytes()).expect("valid header")
}

fn json_response(status: u16, body: String) -> Response<std::io::Cursor<Vec<u8>>> {
    Response::from_string(body)
        .with_status_code(status)
        .with_header(header("Content-Type", "application/json"))
}

fn error(status: u16, message: &str) -> Response<std::io::Cursor<Vec<u8>>> {
    json_response(status, serde_json::json!({ "error": message }).to_string())
}

fn authorised(req: &Request, token: &Option<String>) -> bool {
    let Some(t) = token else { return true };
    let bearer = format!("Bearer {t}");
    let by_header = req
        .headers()
        .iter()
        .any(|h| h.field.equiv("Authorization") && h.value.as_str() == bearer);
    let by_query = req
        .url()
        .split_once('?')
        .is_some_and(|(_, q)| q.split('&').any(|kv| kv == format!("token={t}")));
    by_header || by_query
}

fn read_file(path: &Path) -> Result<String, FeedError> {
    std::fs::read_to_string(path).map_err(|source| FeedError::Read {
        path: path.to_path_buf(),
        source,
    })
}

fn alerts_array(path: &Path) -> Result<String, FeedError> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(source) => {
            return Err(FeedError::Read {
                path: path.to_path_buf(),
                source,
            })
        }
    };
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    Ok(format!("[{}]", lines.join(",")))
}

fn orders_json(store: &Store) -> Result<String, FeedError> {
    let all = store.all()?;
    Ok(serde_json::to_string(&all).expect("orders serialise"))
}

fn open_store(db: &Path) -> Result<Store, FeedError> {
    Ok(Store::open(db)?)
}

fn handle(mut req: Request, o: &ServeOptions) {
    if !authorised(&req, &o.token) {
        let _ = req.respond(error(401, "missing or wrong token"));
        return;
    }
    let path = req.url().split('?').next().unwrap_or("").to_string();
    let method = req.method().clone();
    if method == Method::Get && path == "/api/events" {
        events(req, o);
        return;
    }
    let result: Result<Response<std::io::Cursor<Vec<u8>>>, (u16, String)> = (|| {
        let internal = |e: FeedError| (500u16, e.to_string());
        match (&method, path.as_str()) {
            (Method::Get, "/") | (Method::Get, "/index.html") => {
                Ok(Response::from_string(DASHBOARD_HTML)
                    .with_header(header("Content-Type", "text/html; charset=utf-8")))
            }
            (Method::Get, "/api/segments") => Ok(json_response(
                200,
                read_file(&o.out_dir.join("segments.json")).map_err(internal)?,
            )),
            (Method::Get, "/api/segments.geojson") => Ok(json_response(
                200,
                read_file(&o.out_dir.join("segments.geojson")).map_err(internal)?,
            )
            .with_header(header("Content-Type", "application/geo+json"))),
            (Method::Get, "/api/alerts") => Ok(json_response(
                200,
                alerts_array(&o.out_dir.join("alerts.jsonl")).map_err(internal)?,
            )),
            (Method::Get, "/api/orders") => Ok(json_response(
                200,
                orders_json(&open_store(&o.orders_db).map_err(internal)?).map_err(internal)?,
            )),
            (Method::Post, p) if p.starts_with("/api/orders/") => {
                let rest = &p["/api/orders/".len()..];
                let (id, action) = rest
                    .split_once('/')
                    .ok_or((404, "no such endpoint".to_string()))?;
                let id: i64 = id
                    .parse()
                    .map_err(|_| (400, format!("`{id}` is not an order id")))?;
                let mut body = String::new();
                let _ = req.as_reader().take(64 * 1024).read_to_string(&mut body);
                // No body: the crew acts now. A body must give the time: a missing or non-integer `at_ms`
                // is the client's mistake, not "now".
                let at_ms = if body.trim().is_empty() {
                    jiff::Timestamp::now().as_millisecond()
                } else {
                    let v: serde_json::Value =
                        serde_json::from_str(&body).map_err(|e| (400, format!("body: {e}")))?;
                    v.get("at_ms").and_then(serde_json::Value::as_i64).ok_or((
                        400,
                        "body: `at_ms` must be an integer (milliseconds since 1970-01-01 UTC)"
                            .to_string(),
                    ))?
                };
                let store = open_store(&o.orders_db).map_err(internal)?;
                let result = match action {
                    "ack" => store.acknowledge(id, at_ms),
                    "done" => store.done(id, at_ms),
                    _ => return Err((404, format!("unknown action `{action}` (ack or done)"))),
                };
                match result {
                    Ok(order) => Ok(json_response(
                        200,
                        serde_json::to_string(&order).expect("order serialises"),
                    )),
                    Err(haulmon_engine::orders::OrderError::NotFound(_)) => {
                        Err((404, format!("no work order {id}")))
                    }
                    Err(e @ haulmon_engine::orders::OrderError::BadTransition { .. }) => {
                        Err((409, e.to_string()))
                    }
                    Err(e @ haulmon_engine::orders::OrderError::BadTime(_)) => {
                        Err((400, e.to_string()))
                    }
                    Err(e) => Err((500, e.to_string())),
                }
            }
            _ => Err((404, format!("no such endpoint: {method} {path}"))),
        }
    })();
    let response = result.unwrap_or_else(|(status, message)| error(status, &message));
    let _ = req.respond(response);
}

/// Server-Sent Events: the order list on connect and whenever it changes; each new alert line.
fn events(req: Request, o: &ServeOptions) {
    let mut w = req.into_writer();
    let head = "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-cache\r\n\
                Connection: keep-alive\r\n\r\n";
    if w.write_all(head.as_bytes()).is_err() {
        return;
    }
    // One connection for the stream's life; WAL lets it read while others write.
    let Ok(store) = open_store(&o.orders_db) else {
        return;
    };
    let alerts = o.out_dir.join("alerts.jsonl");
    // Alerts already in the file are history (GET /api/alerts); the stream sends what arrives after.
    let mut alert_offset = std::fs::metadata(&alerts).map_or(0, |m| m.len());
    let mut last_orders = String::new();
    let mut ticks = 0u64;
    loop {
        let mut out = String::new();
        if let Ok(now) = orders_json(&store) {
            if now != last_orders {
                out.push_str(&format!("event: orders\ndata: {now}\n\n"));
                last_orders = now;
            }
        }
        if let Ok(mut f) = std::fs::File::open(&alerts) {
            let len = f.metadata().map_or(0, |m| m.len());
            if len > alert_offset {
                use std::io::Seek;
                let mut buf = String::new();
                if f.seek(std::io::SeekFrom::Start(alert_offset)).is_ok()
                    && f.read_to_string(&mut buf).is_ok()
                {
                    // Only whole lines; a line being written waits for the next tick.
                    let complete = buf.rfind('\n').map_or(0, |i| i + 1);
                    for line in buf[..complete].lines().filter(|l| !l.trim().is_empty()) {
                        out.push_str(&format!("event: alert\ndata: {line}\n\n"));
                    }
                    alert_offset += complete as u64;
                }
            }
        }
        ticks += 1;
        if out.is_empty() && ticks.is_multiple_of(30) {
            // A comment line every 15 s keeps proxies from closing an idle stream.
            out.push_str(": keep-alive\n\n");
        }
        if !out.is_empty() && (w.write_all(out.as_bytes()).is_err() || w.flush().is_err()) {
            return; // the client went away
        }
        std::thread::sleep(Duration::from_millis(500));
    }
}

/// Run the server until the process ends. `ready` gets the bound address (port 0 picks one).
pub fn serve(o: ServeOptions, ready: impl FnOnce(SocketAddr)) -> Result<(), FeedError> {
    check_bind(&o.bind, &o.token)?;
    if !o.out_dir.join("segments.json").exists() {
        return Err(FeedError::NotAReplayFolder(o.out_dir.clone()));
    }
    // Create the database (and its tables) up front so the first request finds it.
    open_store(&o.orders_db)?;
    let server = Server::http(o.bind).map_err(|source| FeedError::Listen {
        addr: o.bind,
        source,
    })?;
    let addr = server.server_addr().to_ip().ok_or(FeedError::NoAddress)?;
    ready(addr);
    for req in server.incoming_requests() {
        let o = o.clone();
        std::thread::spawn(move || handle(req, &o));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_rule() {
        let local: SocketAddr = "127.0.0.1:8642".parse().unwrap();
        let any: SocketAddr = "0.0.0.0:8642".parse().unwrap();
        assert!(check_bind(&local, &None).is_ok());
        assert!(check_bind(&any, &None)
            .unwrap_err()
            .to_string()
            .contains("--token"));
        assert!(check_bind(&any, &Some(String::new())).is_err());
        assert!(check_bind(&any, &Some("s3cret".into())).is_ok());
    }
}
