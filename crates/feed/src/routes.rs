//! The feed's HTTP API (docs/FEED.md): the routes, their guards, and the event stream.

use std::collections::VecDeque;
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::body::Body;
use axum::extract::{Path, RawQuery, Request, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::middleware::{self, Next};
use axum::response::sse::{Event as SseEvent, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::Router;
use tokio::sync::{watch, OwnedSemaphorePermit, Semaphore};

use crate::alert_log::AlertQuery;
use crate::bus::{At, Resume};
use crate::guard::{Guard, Proof};
use crate::series;
use crate::server::Limits;
use crate::Feed;
use haulmon_engine::incident_store::{
    self, shown, Act, IncidentError, IncidentStore, Query, StateFilter,
};
use haulmon_engine::orders::{self, OrderError, Store};

pub const DASHBOARD_HTML: &str = include_str!("dashboard.html");
/// The dashboard's script and styles, files of their own: the Content-Security-Policy runs no inline
/// script and applies no inline style.
pub const DASHBOARD_JS: &str = include_str!("dashboard.js");
pub const DASHBOARD_CSS: &str = include_str!("dashboard.css");
/// The dashboard's icon (without one a browser asks for /favicon.ico and logs the 404 as an error).
pub const DASHBOARD_ICON: &str = include_str!("favicon.svg");
/// uPlot, the charts' library, vendored (crates/feed/src/vendor/uplot/README.md): served by the feed,
/// so that the page needs nothing from the internet.
pub const UPLOT_JS: &str = include_str!("vendor/uplot/uPlot.iife.min.js");
pub const UPLOT_CSS: &str = include_str!("vendor/uplot/uPlot.min.css");
pub const UPLOT_LICENSE: &str = include_str!("vendor/uplot/LICENSE");

/// What a page of the feed may load and who may frame it: only the feed's own files, no inline script
/// or style, no frame anywhere (clickjacking).
pub const CONTENT_SECURITY_POLICY: &str =
    "default-src 'self'; frame-ancestors 'none'; script-src 'self'";

/// Alerts per page at most (`limit`), and when none is asked for.
const MAX_ALERTS: usize = 5000;
const DEFAULT_ALERTS: usize = 100;

#[derive(Clone)]
struct App {
    feed: Arc<Feed>,
    guard: Arc<Guard>,
    limits: Arc<Limits>,
    streams: Arc<Semaphore>,
    shutdown: watch::Receiver<bool>,
}

fn json(status: u16, body: String) -> Response {
    let mut r = Response::new(Body::from(body));
    *r.status_mut() = StatusCode::from_u16(status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/json"),
    );
    r
}

fn error(status: u16, message: &str) -> Response {
    let mut r = json(status, serde_json::json!({ "error": message }).to_string());
    if status == 401 {
        // RFC 9110 §11.6.1: a 401 names the scheme that would do.
        r.headers_mut()
            .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
    }
    r
}

/// Blocking work (SQLite, the alerts file) off the async workers.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, Response> + Send + 'static,
) -> Result<T, Response> {
    tokio::task::spawn_blocking(f)
        .await
        .unwrap_or_else(|e| Err(error(500, &format!("internal error: {e}"))))
}

fn order_error(e: OrderError) -> Response {
    match e {
        OrderError::NotFound(id) => error(404, &format!("no work order {id}")),
        e @ OrderError::BadTransition { .. } => error(409, &e.to_string()),
        e @ (OrderError::BadTime(_)
        | OrderError::BadActor(_)
        | OrderError::BeforeTimeline { .. }
        | OrderError::TooFarAhead { .. }) => error(400, &e.to_string()),
        e => error(500, &e.to_string()),
    }
}

/// Every request of the feed (the Host is checked before, by [`served`]): the target's length (a
/// keep-alive request the first-line check did not see), the token, and for state changes the forgery
/// checks. The first load with `?token=` gets the cookie.
async fn check(State(app): State<App>, req: Request, next: Next) -> Response {
    let target = req.uri().path_and_query().map_or(0, |p| p.as_str().len());
    if target > app.limits.max_url_bytes {
        return error(414, "request target too long");
    }
    let headers = req.headers();
    let Some(proof) = app.guard.authorise(headers, req.uri().query()) else {
        return error(401, "missing or wrong token");
    };
    if let Some((status, message)) = app.guard.forgery(req.method(), headers) {
        return error(status, &message);
    }
    let secure = headers
        .get("x-forwarded-proto")
        .is_some_and(|v| v.as_bytes() == b"https");
    let mut response = next.run(req).await;
    if proof == Proof::Query {
        if let Some(c) = app
            .guard
            .cookie(secure)
            .and_then(|c| HeaderValue::from_str(&c).ok())
        {
            response.headers_mut().insert(header::SET_COOKIE, c);
        }
    }
    response
}

/// A file of the dashboard, embedded in the binary.
fn file(body: &'static str, content_type: &'static str) -> Response {
    let mut r = Response::new(Body::from(body));
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    // The token may be in the page's URL: never send it on as a Referer.
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    r
}

async fn dashboard() -> Response {
    file(DASHBOARD_HTML, "text/html; charset=utf-8")
}

async fn dashboard_js() -> Response {
    file(DASHBOARD_JS, "text/javascript; charset=utf-8")
}

async fn dashboard_css() -> Response {
    file(DASHBOARD_CSS, "text/css; charset=utf-8")
}

async fn dashboard_icon() -> Response {
    file(DASHBOARD_ICON, "image/svg+xml")
}

async fn uplot_js() -> Response {
    file(UPLOT_JS, "text/javascript; charset=utf-8")
}

async fn uplot_css() -> Response {
    file(UPLOT_CSS, "text/css; charset=utf-8")
}

async fn uplot_license() -> Response {
    file(UPLOT_LICENSE, "text/plain; charset=utf-8")
}

async fn segments(State(app): State<App>) -> Response {
    json(200, app.feed.segments().0.to_string())
}

async fn segments_geojson(State(app): State<App>) -> Response {
    let mut r = json(200, app.feed.segments().1.to_string());
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/geo+json"),
    );
    r
}

/// The learned road network in force (an empty collection without one).
async fn roads_geojson(State(app): State<App>) -> Response {
    let mut r = json(200, app.feed.roads().to_string());
    r.headers_mut().insert(
        header::CONTENT_TYPE,
        HeaderValue::from_static("application/geo+json"),
    );
    r
}

/// A time parameter: milliseconds since 1970 or RFC 3339, as the alerts' `start` text. The message is
/// the feed's own (jiff's wording names its parser's internals: "failed to parse year in date").
fn time_param(key: &str, v: &str) -> Result<String, Response> {
    let bad = || {
        error(
            400,
            &format!(
                "`{key}` {} is not a time: give ms since 1970 or RFC 3339 \
                 (2019-07-01T12:00:00Z, 2019-07-01T12:00:00.250+08:00), between 1970 and 9999",
                shown(v)
            ),
        )
    };
    let ms = match v.parse::<i64>() {
        Ok(ms) => ms,
        Err(_) => haulmon_core::time::parse_rfc3339_ms(v).ok_or_else(bad)?,
    };
    haulmon_engine::orders::check_time(ms).map_err(|_| bad())?;
    Ok(haulmon_core::time::format_utc_ms(ms))
}

/// A name a request gave (a parameter, a field, an action), as a message repeats it: in backticks when
/// it is short plain ASCII, else quoted and escaped, cut short ([`shown`]): a name with a bidi override
/// or an escape sequence cannot turn the message around.
fn named(text: &str) -> String {
    let plain = |c: char| c.is_ascii_graphic() && c != '`';
    if text.len() <= incident_store::SHOWN_CHARS && !text.is_empty() && text.chars().all(plain) {
        format!("`{text}`")
    } else {
        shown(text)
    }
}

/// A query's parameters, decoded, each given once: a repeated one is 400, not the last one winning
/// (found from outside: `?view=grader&view=maintenance` gave the maintenance view past the grader's).
/// Every route that takes parameters reads them through this.
fn query_pairs(raw: Option<&str>) -> Result<Vec<(String, String)>, Response> {
    let mut pairs: Vec<(String, String)> = Vec::new();
    for (k, v) in form_urlencoded::parse(raw.unwrap_or("").as_bytes()) {
        if pairs.iter().any(|(seen, _)| *seen == k) {
            return Err(error(
                400,
                &format!(
                    "parameter {} given more than once: give each parameter once",
                    named(&k)
                ),
            ));
        }
        pairs.push((k.into_owned(), v.into_owned()));
    }
    Ok(pairs)
}

/// An unknown parameter's answer, its name escaped and cut short.
fn unknown_parameter(name: &str) -> Response {
    error(400, &format!("unknown parameter {}", named(name)))
}

fn alert_query(raw: Option<&str>) -> Result<AlertQuery, Response> {
    let mut q = AlertQuery {
        limit: DEFAULT_ALERTS,
        ..Default::default()
    };
    for (k, v) in query_pairs(raw)? {
        match k.as_str() {
            "since" => q.since = Some(time_param("since", &v)?),
            "until" => q.until = Some(time_param("until", &v)?),
            "truck" => q.truck = Some(v),
            "kind" => q.kind = Some(v),
            "limit" => {
                q.limit = v
                    .parse()
                    .ok()
                    .filter(|n| (1..=MAX_ALERTS).contains(n))
                    .ok_or_else(|| error(400, &format!("`limit` must be 1 to {MAX_ALERTS}")))?
            }
            "from" => {
                q.from = Some(
                    v.parse()
                        .map_err(|_| error(400, "`from` must be the `next` of an earlier page"))?,
                )
            }
            "token" => {}
            other => return Err(unknown_parameter(other)),
        }
    }
    Ok(q)
}

async fn alerts(State(app): State<App>, RawQuery(raw): RawQuery) -> Response {
    let q = match alert_query(raw.as_deref()) {
        Ok(q) => q,
        Err(r) => return r,
    };
    let feed = app.feed.clone();
    let page = blocking(move || {
        feed.alerts.query(&q).map_err(|e| match e {
            e @ crate::alert_log::AlertLogError::BadOffset(_) => error(400, &e.to_string()),
            e => error(500, &e.to_string()),
        })
    })
    .await;
    match page {
        Ok(p) => json(
            200,
            format!(
                "{{\"alerts\":[{}],\"next\":{}}}",
                p.alerts.join(","),
                p.next.map_or("null".to_string(), |n| n.to_string())
            ),
        ),
        Err(r) => r,
    }
}

async fn orders(State(app): State<App>) -> Response {
    let feed = app.feed.clone();
    match blocking(move || feed.orders_json().map_err(order_error)).await {
        Ok(text) => json(200, text),
        Err(r) => r,
    }
}

/// The answer of a route that takes no parameter but the token (`answer`, JSON), or the refusal of
/// its query: one check for `/api/fatigue`, `/api/fleet` and `/api/view`.
fn fixed_answer(raw: Option<&str>, answer: impl FnOnce() -> Arc<str>) -> Response {
    let pairs = match query_pairs(raw) {
        Ok(p) => p,
        Err(r) => return r,
    };
    if let Some((other, _)) = pairs.iter().find(|(k, _)| k != "token") {
        return unknown_parameter(other);
    }
    json(200, answer().to_string())
}

/// `GET /api/fatigue`: the frame fatigue of the newest summary (crate::fatigue); no parameter but the
/// token.
async fn fatigue(State(app): State<App>, RawQuery(raw): RawQuery) -> Response {
    fixed_answer(raw.as_deref(), || app.feed.fatigue())
}

/// `GET /api/view`: how the dashboard shows units and times (crate::View); no parameter but the token.
async fn view(State(app): State<App>, RawQuery(raw): RawQuery) -> Response {
    fixed_answer(raw.as_deref(), || app.feed.view())
}

/// `GET /api/fleet`: the fleet table of the newest summary (crate::fleet); no parameter but the token.
async fn fleet(State(app): State<App>, RawQuery(raw): RawQuery) -> Response {
    fixed_answer(raw.as_deref(), || app.feed.fleet())
}

/// A number as a series route takes it: decimal digits only (Rust's parser also takes `+5`).
fn digits(v: &str) -> Option<&str> {
    (!v.is_empty() && v.len() <= 20 && v.bytes().all(|b| b.is_ascii_digit())).then_some(v)
}

/// The parameters of `GET /api/series/truck` and `/api/series/segment`: the series' `key` (`truck`
/// or `segment`), `from_ms`, `to_ms`, `span_ms` and `buckets`.
fn series_query(raw: Option<&str>, key: &str) -> Result<(String, series::Range), Response> {
    let mut name = None;
    let mut range = series::Range {
        from_ms: None,
        to_ms: None,
        span_ms: None,
        buckets: series::DEFAULT_BUCKETS,
    };
    let time = |v: &str, k: &str| {
        digits(v)
            .and_then(|v| v.parse::<i64>().ok())
            .filter(|t| haulmon_engine::orders::check_time(*t).is_ok())
            .ok_or_else(|| {
                error(
                    400,
                    &format!(
                        "`{k}` must be a time in milliseconds since 1970-01-01 UTC, within the \
                         years the work orders take"
                    ),
                )
            })
    };
    for (k, v) in query_pairs(raw)? {
        match k.as_str() {
            k2 if k2 == key => name = Some(v),
            "from_ms" => range.from_ms = Some(time(&v, "from_ms")?),
            "to_ms" => range.to_ms = Some(time(&v, "to_ms")?),
            "span_ms" => {
                range.span_ms = Some(
                    digits(&v)
                        .and_then(|v| v.parse::<i64>().ok())
                        .filter(|s| (60_000..=series::MAX_SPAN_MS).contains(s))
                        .ok_or_else(|| {
                            error(
                                400,
                                &format!(
                                    "`span_ms` must be 60000 to {} (one minute to 20 years, ms)",
                                    series::MAX_SPAN_MS
                                ),
                            )
                        })?,
                )
            }
            "buckets" => {
                let max = series::MAX_BUCKETS;
                range.buckets = digits(&v)
                    .and_then(|v| v.parse().ok())
                    .filter(|n| (1..=max).contains(n))
                    .ok_or_else(|| error(400, &format!("`buckets` must be 1 to {max}")))?
            }
            "token" => {}
            other => return Err(unknown_parameter(other)),
        }
    }
    if let (Some(a), Some(b)) = (range.from_ms, range.to_ms) {
        if b <= a {
            return Err(error(400, "`to_ms` must be after `from_ms`"));
        }
    }
    if range.from_ms.is_some() && range.span_ms.is_some() {
        return Err(error(400, "give `from_ms` or `span_ms`, not both"));
    }
    let name = name.ok_or_else(|| error(400, &format!("`{key}` is needed")))?;
    Ok((name, range))
}

/// `GET /api/series/truck?truck=ID`: a truck's rack, pitch and roll (minimum and maximum), the mean
/// of its moving samples by load state (the static bias's trend), its largest DFC, payload and speed,
/// per bucket (docs/FEED.md).
async fn series_truck(State(app): State<App>, RawQuery(raw): RawQuery) -> Response {
    let (truck, range) = match series_query(raw.as_deref(), "truck") {
        Ok(q) => q,
        Err(r) => return r,
    };
    let feed = app.feed.clone();
    let answer = blocking(move || {
        feed.series.catch_up();
        Ok(feed.series.truck(&truck, range))
    })
    .await;
    match answer {
        Ok(text) => json(200, text),
        Err(r) => r,
    }
}

/// `GET /api/series/segment?segment=N`: a segment's passes, tonnage and G(n0) with its standard
/// error per bucket, when it was graded, and the last grading's before and after (docs/FEED.md).
async fn series_segment(State(app): State<App>, RawQuery(raw): RawQuery) -> Response {
    let (segment, range) = match series_query(raw.as_deref(), "segment") {
        Ok(q) => q,
        Err(r) => return r,
    };
    let Some(segment) = digits(&segment).and_then(|s| s.parse::<u32>().ok()) else {
        return error(
            400,
            "`segment` must be a segment number (segments.json's `segment`)",
        );
    };
    let feed = app.feed.clone();
    let answer = blocking(move || {
        feed.series.catch_up();
        let orders = Store::open(&feed.orders_db)
            .and_then(|s| s.all())
            .map_err(order_error)?;
        let mut gradings: Vec<i64> = orders
            .iter()
            .filter(|o| o.segment == segment as usize)
            .filter_map(|o| o.graded_ms)
            .collect();
        gradings.sort_unstable();
        let passes = feed
            .compare_passes
            .load(std::sync::atomic::Ordering::Relaxed);
        Ok(feed.series.segment(segment, range, &gradings, passes))
    })
    .await;
    match answer {
        Ok(text) => json(200, text),
        Err(r) => r,
    }
}

/// What a crew action's body takes: the work orders' actions need `at_ms` in any body; the incidents'
/// take it as optional (now without it), and a snooze needs `until_ms`.
struct CrewFields {
    at_required: bool,
    until: bool,
}

const ORDER_ACTION: CrewFields = CrewFields {
    at_required: true,
    until: false,
};

/// A crew action's body, checked.
struct CrewBody {
    at_ms: i64,
    by: Option<String>,
    until_ms: Option<i64>,
}

/// An integer time field of a body (its calendar check is the store's).
fn body_time(v: &serde_json::Value, key: &str) -> Result<Option<i64>, Response> {
    match v.get(key) {
        None => Ok(None),
        Some(t) => t.as_i64().map(Some).ok_or_else(|| {
            error(
                400,
                &format!("body: `{key}` must be an integer (milliseconds since 1970-01-01 UTC)"),
            )
        }),
    }
}

/// The body of a crew action: none (the crew acts now, as the CLI without --at), or `{"at_ms": T}` with
/// an optional `"by": NAME` for the audit trail (the store's rule: `orders::check_actor`), and for a
/// snooze `"until_ms": T`. Any other field is refused, so that a misspelt `by` is not dropped unseen.
fn crew_body(body: &[u8], f: &CrewFields) -> Result<CrewBody, Response> {
    let now = jiff::Timestamp::now().as_millisecond();
    if body.iter().all(u8::is_ascii_whitespace) {
        if f.until {
            return Err(error(400, "body: a snooze needs `until_ms`"));
        }
        return Ok(CrewBody {
            at_ms: now,
            by: None,
            until_ms: None,
        });
    }
    let v: serde_json::Value =
        serde_json::from_slice(body).map_err(|e| error(400, &format!("body: {e}")))?;
    let names = if f.until {
        "at_ms, by and until_ms"
    } else {
        "at_ms and by"
    };
    if !v.is_object() {
        return Err(error(
            400,
            &format!("body: must be a JSON object ({names} are known), or empty"),
        ));
    }
    // serde_json keeps the last of a repeated key: `{"by": "Ana", "by": "Ben"}` must not be taken
    // as either.
    serde_json::from_slice::<OnceEach>(body).map_err(|e| error(400, &format!("body: {e}")))?;
    let known = |k: &str| matches!(k, "at_ms" | "by") || (f.until && k == "until_ms");
    if let Some(other) = v
        .as_object()
        .and_then(|o| o.keys().find(|k| !known(k.as_str())))
    {
        return Err(error(
            400,
            &format!("body: unknown field {} ({names} are known)", named(other)),
        ));
    }
    let at_ms = match body_time(&v, "at_ms")? {
        Some(t) => t,
        None if f.at_required => {
            return Err(error(
                400,
                "body: `at_ms` must be an integer (milliseconds since 1970-01-01 UTC)",
            ))
        }
        None => now,
    };
    let until_ms = body_time(&v, "until_ms")?;
    if f.until && until_ms.is_none() {
        return Err(error(400, "body: a snooze needs `until_ms`"));
    }
    let by = match v.get("by") {
        None | Some(serde_json::Value::Null) => None,
        Some(serde_json::Value::String(s)) => Some(
            orders::check_actor(s)
                .map_err(|e| error(400, &format!("body: {e}")))?
                .to_string(),
        ),
        Some(_) => return Err(error(400, "body: `by` must be a string")),
    };
    Ok(CrewBody {
        at_ms,
        by,
        until_ms,
    })
}

/// A JSON object whose keys are each given once (its values are not kept): a repeated key is an error
/// naming it.
struct OnceEach;

impl<'de> serde::Deserialize<'de> for OnceEach {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Keys;
        impl<'de> serde::de::Visitor<'de> for Keys {
            type Value = OnceEach;
            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a JSON object")
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> Result<OnceEach, A::Error> {
                let mut seen: Vec<String> = Vec::new();
                while let Some(key) = map.next_key::<String>()? {
                    if seen.contains(&key) {
                        return Err(serde::de::Error::custom(format_args!(
                            "field {} given more than once",
                            named(&key)
                        )));
                    }
                    map.next_value::<serde::de::IgnoredAny>()?;
                    seen.push(key);
                }
                Ok(OnceEach)
            }
        }
        d.deserialize_map(Keys)
    }
}

/// A crew action's request body under the feed's limits (a declared length over `max_body_bytes` is 413
/// before anything is read), read and checked: what the work orders' and the incidents' actions share.
async fn crew_request(
    app: &App,
    headers: &HeaderMap,
    body: Body,
    fields: &CrewFields,
) -> Result<CrewBody, Response> {
    let max = app.limits.max_body_bytes;
    let declared = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    if declared.is_some_and(|n| n > max as u64) {
        return Err(error(413, &format!("body larger than {max} bytes")));
    }
    let bytes = read_body(body, max, app.limits.body_timeout).await?;
    crew_body(&bytes, fields)
}

/// The body, at most `max` bytes: 413 beyond, 400 when it cannot be read (a broken chunked encoding, a
/// connection cut short), 408 when it does not arrive within `timeout`.
async fn read_body(body: Body, max: usize, timeout: Duration) -> Result<Vec<u8>, Response> {
    use futures_util::StreamExt as _;
    let read = async {
        let mut frames = body.into_data_stream();
        let mut bytes = Vec::new();
        while let Some(frame) = frames.next().await {
            let frame = frame.map_err(|e| error(400, &format!("body: cannot be read: {e}")))?;
            if bytes.len() + frame.len() > max {
                return Err(error(413, &format!("body larger than {max} bytes")));
            }
            bytes.extend_from_slice(&frame);
        }
        Ok(bytes)
    };
    tokio::time::timeout(timeout, read)
        .await
        .unwrap_or_else(|_| Err(error(408, "the body did not arrive in time")))
}

async fn act(
    State(app): State<App>,
    Path((id, action)): Path<(String, String)>,
    headers: HeaderMap,
    body: Body,
) -> Response {
    let Ok(id) = id.parse::<i64>() else {
        return error(400, &format!("{} is not an order id", named(&id)));
    };
    if !matches!(action.as_str(), "ack" | "done") {
        return error(
            404,
            &format!("unknown action {} (ack or done)", named(&action)),
        );
    }
    let CrewBody { at_ms, by, .. } = match crew_request(&app, &headers, body, &ORDER_ACTION).await {
        Ok(v) => v,
        Err(r) => return r,
    };
    let feed = app.feed.clone();
    let done = blocking(move || {
        let store = Store::open(&feed.orders_db).map_err(order_error)?;
        let order = match action.as_str() {
            "ack" => store.acknowledge(id, at_ms, by.as_deref()),
            _ => store.done(id, at_ms, by.as_deref()),
        }
        .map_err(order_error)?;
        Ok(serde_json::to_string(&order).expect("order serialises"))
    })
    .await;
    match done {
        Ok(text) => {
            app.feed.orders_changed();
            json(200, text)
        }
        Err(r) => r,
    }
}

fn incident_error(e: IncidentError) -> Response {
    match e {
        e @ IncidentError::NotFound(_) => error(404, &e.to_string()),
        e @ (IncidentError::Closed { .. } | IncidentError::AlreadyAcknowledged { .. }) => {
            error(409, &e.to_string())
        }
        e @ (IncidentError::BadTime(_)
        | IncidentError::BadActor(_)
        | IncidentError::BeforeTimeline { .. }
        | IncidentError::TooFarAhead { .. }
        | IncidentError::BadUntil { .. }) => error(400, &e.to_string()),
        e => error(500, &e.to_string()),
    }
}

/// `GET /api/incidents`' parameters: `cause`, `state`, `view`, `snoozed`, `limit`.
fn incident_query(raw: Option<&str>) -> Result<Query, Response> {
    let mut q = Query::default();
    for (k, v) in query_pairs(raw)? {
        match k.as_str() {
            "cause" => {
                q.cause = Some(
                    incident_store::parse_cause(&v)
                        .ok_or_else(|| error(400, "`cause` must be road, load, truck or sensor"))?,
                )
            }
            "state" => {
                q.state = StateFilter::parse(&v)
                    .ok_or_else(|| error(400, "`state` must be open, closed or all"))?
            }
            "view" => {
                q.view = Some(incident_store::View::parse(&v).ok_or_else(|| {
                    error(400, "`view` must be grader, maintenance or dispatcher")
                })?)
            }
            "snoozed" => {
                q.snoozed = match v.as_str() {
                    "hide" => false,
                    "show" => true,
                    _ => return Err(error(400, "`snoozed` must be hide or show")),
                }
            }
            "limit" => {
                let max = incident_store::MAX_LIST;
                q.limit = v
                    .parse()
                    .ok()
                    .filter(|n| (1..=max).contains(n))
                    .ok_or_else(|| error(400, &format!("`limit` must be 1 to {max}")))?
            }
            "token" => {}
            other => return Err(unknown_parameter(other)),
        }
    }
    Ok(q)
}

async fn incidents(State(app): State<App>, RawQuery(raw): RawQuery) -> Response {
    let q = match incident_query(raw.as_deref()) {
        Ok(q) => q,
        Err(r) => return r,
    };
    let feed = app.feed.clone();
    let listed = blocking(move || {
        let store = IncidentStore::open(&feed.orders_db).map_err(incident_error)?;
        let (list, matched) = store.list(&q).map_err(incident_error)?;
        let list = serde_json::to_string(&list).expect("incidents serialise");
        Ok(format!("{{\"incidents\":{list},\"matched\":{matched}}}"))
    })
    .await;
    match listed {
        Ok(text) => json(200, text),
        Err(r) => r,
    }
}

/// `GET /api/incidents/ID`: the incident, its records (the evidence, as incidents.jsonl has them) and
/// the actions taken on it.
async fn incident(State(app): State<App>, Path(id): Path<String>) -> Response {
    let feed = app.feed.clone();
    let got = blocking(move || {
        let store = IncidentStore::open(&feed.orders_db).map_err(incident_error)?;
        let i = store.get(&id).map_err(incident_error)?;
        // The records as the store keeps them: incidents.jsonl's lines, JSON checked when folded.
        let records = store.records(&id).map_err(incident_error)?.join(",");
        let actions = store.actions(&id).map_err(incident_error)?;
        let item = serde_json::to_string(&i).expect("incident serialises");
        let fields = item.strip_suffix('}').unwrap_or(&item);
        let actions = serde_json::to_string(&actions).expect("actions serialise");
        Ok(format!(
            "{fields},\"records\":[{records}],\"actions\":{actions}}}"
        ))
    })
    .await;
    match got {
        Ok(text) => json(200, text),
        Err(r) => r,
    }
}

/// `POST /api/incidents/ID/ack` and `POST /api/incidents/ID/snooze`: the work orders' checks on who,
/// when and the body ([`crew_request`]), `at_ms` optional, a snooze with `until_ms`.
async fn incident_act(
    State(app): State<App>,
    Path((id, action)): Path<(String, String)>,
    headers: HeaderMap,
    body: Body,
) -> Response {
    let fields = match action.as_str() {
        "ack" => CrewFields {
            at_required: false,
            until: false,
        },
        "snooze" => CrewFields {
            at_required: false,
            until: true,
        },
        _ => {
            return error(
                404,
                &format!("unknown action {} (ack or snooze)", named(&action)),
            )
        }
    };
    let CrewBody {
        at_ms,
        by,
        until_ms,
    } = match crew_request(&app, &headers, body, &fields).await {
        Ok(v) => v,
        Err(r) => return r,
    };
    let act = match until_ms {
        Some(until_ms) => Act::Snooze { until_ms },
        None => Act::Acknowledge,
    };
    let feed = app.feed.clone();
    let done = blocking(move || {
        let store = IncidentStore::open(&feed.orders_db).map_err(incident_error)?;
        let i = store
            .act(&id, at_ms, by.as_deref(), act)
            .map_err(incident_error)?;
        Ok(serde_json::to_string(&i).expect("incident serialises"))
    })
    .await;
    match done {
        Ok(text) => {
            // The stream's `incident_action` event now, not at the watcher's next look.
            app.feed.orders_changed();
            json(200, text)
        }
        Err(r) => r,
    }
}

/// An event stream's state between events: a cursor into the feed's one history (crate::bus), never a
/// copy of it, so that a stream whose client reads slowly, or not at all, holds no more than the event
/// being sent and what its connection's writes buffer.
struct Stream {
    feed: Arc<Feed>,
    /// The number of the next event to send.
    cursor: u64,
    published: watch::Receiver<u64>,
    /// What goes first: `resync` and the order list (two events at most).
    first: VecDeque<SseEvent>,
    shutdown: watch::Receiver<bool>,
    _slot: OwnedSemaphorePermit,
}

fn resync() -> SseEvent {
    SseEvent::default().event("resync").data("{}")
}

impl Stream {
    async fn next(mut self) -> Option<(Result<SseEvent, Infallible>, Stream)> {
        loop {
            if let Some(e) = self.first.pop_front() {
                return Some((Ok(e), self));
            }
            match self.feed.bus.at(self.cursor) {
                At::Event(e) => {
                    self.cursor = e.n + 1;
                    let event = SseEvent::default()
                        .id(self.feed.bus.id(e.n))
                        .event(e.kind)
                        .data(&e.data);
                    return Some((Ok(event), self));
                }
                // Fell behind by more than the history holds: the client must reload.
                At::Gone { next } => {
                    self.cursor = next;
                    return Some((Ok(resync()), self));
                }
                At::Ahead => {}
            }
            let cursor = self.cursor;
            tokio::select! {
                got = self.published.wait_for(|&last| last >= cursor) => {
                    if got.is_err() {
                        return None;
                    }
                }
                _ = crate::server::stopped(&mut self.shutdown) => return None,
            }
        }
    }
}

/// `GET /api/events`: Server-Sent Events. A fresh client first gets the order list; one that reconnects
/// with `Last-Event-ID` gets the events it missed, or `resync` (reload) when they are no longer held.
async fn events(State(app): State<App>, headers: HeaderMap) -> Response {
    let Ok(slot) = app.streams.clone().try_acquire_owned() else {
        return error(503, "too many event streams (feed.max_event_streams)");
    };
    let last_id = headers
        .get("last-event-id")
        .and_then(|v| v.to_str().ok())
        .map(str::to_string);
    let sub = app.feed.bus.subscribe(last_id.as_deref());
    let mut s = Stream {
        feed: app.feed.clone(),
        cursor: sub.cursor,
        published: sub.published,
        first: VecDeque::new(),
        shutdown: app.shutdown.clone(),
        _slot: slot,
    };
    match sub.resume {
        Resume::Missed => return sse(s),
        Resume::TooOld => s.first.push_back(resync()),
        Resume::Fresh => {}
    }
    let feed = app.feed.clone();
    let text = match blocking(move || feed.orders_json().map_err(order_error)).await {
        Ok(text) => text,
        Err(r) => return r,
    };
    // The list as of the subscription: its id lets a reconnect resume right after it.
    s.first.push_back(
        SseEvent::default()
            .id(app.feed.bus.id(sub.last))
            .event("orders")
            .data(text),
    );
    sse(s)
}

fn sse(s: Stream) -> Response {
    let stream = futures_util::stream::unfold(s, Stream::next);
    // A comment every 15 s keeps proxies from closing an idle stream.
    Sse::new(stream)
        .keep_alive(KeepAlive::new().interval(Duration::from_secs(15)))
        .into_response()
}

async fn not_found(req: Request) -> Response {
    error(
        404,
        &format!("no such endpoint: {} {}", req.method(), req.uri().path()),
    )
}

/// The feed's routes over `feed`, guarded by `guard`.
pub fn router(
    feed: Arc<Feed>,
    guard: Guard,
    limits: &Limits,
    shutdown: watch::Receiver<bool>,
) -> Router {
    let app = App {
        feed,
        guard: Arc::new(guard),
        limits: Arc::new(limits.clone()),
        streams: Arc::new(Semaphore::new(limits.max_event_streams)),
        shutdown,
    };
    Router::new()
        .route("/", get(dashboard))
        .route("/index.html", get(dashboard))
        .route("/dashboard.js", get(dashboard_js))
        .route("/dashboard.css", get(dashboard_css))
        .route("/favicon.svg", get(dashboard_icon))
        .route("/uplot.js", get(uplot_js))
        .route("/uplot.css", get(uplot_css))
        .route("/uplot.LICENSE.txt", get(uplot_license))
        .route("/api/segments", get(segments))
        .route("/api/segments.geojson", get(segments_geojson))
        .route("/api/roads.geojson", get(roads_geojson))
        .route("/api/alerts", get(alerts))
        .route("/api/orders", get(orders))
        .route("/api/fatigue", get(fatigue))
        .route("/api/fleet", get(fleet))
        .route("/api/view", get(view))
        .route("/api/series/truck", get(series_truck))
        .route("/api/series/segment", get(series_segment))
        .route("/api/orders/{id}/{action}", post(act))
        .route("/api/incidents", get(incidents))
        .route("/api/incidents/{id}", get(incident))
        .route("/api/incidents/{id}/{action}", post(incident_act))
        .route("/api/events", get(events))
        .fallback(not_found)
        .layer(middleware::from_fn_with_state(app.clone(), check))
        .with_state(app)
}

/// Refuse a request whose `Host` is not one the server answers to (DNS rebinding): an IP address,
/// localhost, or one of `feed.hosts`.
async fn host(State(guard): State<Arc<Guard>>, req: Request, next: Next) -> Response {
    let host = req
        .headers()
        .get(header::HOST)
        .and_then(|v| v.to_str().ok());
    if !guard.host_allowed(host) {
        return error(
            403,
            &format!(
                "Host {} is not one this feed answers to (feed.hosts)",
                host.unwrap_or("")
            ),
        );
    }
    next.run(req).await
}

/// On every response: no framing (clickjacking), no inline script or style, no sniffing of content
/// types; and no caching of the API's answers (work orders and alerts change, and may need the token).
async fn answer_headers(req: Request, next: Next) -> Response {
    let api = req.uri().path().starts_with("/api/");
    let mut r = next.run(req).await;
    let h = r.headers_mut();
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CONTENT_SECURITY_POLICY),
    );
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    if api {
        h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-store"));
    }
    r
}

/// What every router the feed's server serves gets (the feed's and the daemon's metrics): the Host
/// check, then the response headers on everything, refusals included.
pub(crate) fn served(router: Router, hosts: &[String]) -> Router {
    router
        .layer(middleware::from_fn_with_state(
            Arc::new(Guard::new(None, hosts)),
            host,
        ))
        .layer(middleware::from_fn(answer_headers))
}
