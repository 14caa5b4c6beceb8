//! The grader feed: work orders, alerts and haul-road segments over HTTP as JSON, Server-Sent Events and a
//! small dashboard (docs/FEED.md). `haulmon run` serves it from inside the daemon, where the engine hands
//! each alert and segment report to [`Feed`] as it makes them; `haulmon serve` serves a replay folder
//! with the same routes and rules.
//!
//! Localhost by default. Any other address needs a token, and then every request must carry it
//! (`Authorization: Bearer TOKEN`, the dashboard's cookie, or `?token=TOKEN` on its first load).
//!
//! Threads: the tokio workers the caller's runtime has, plus one that watches the work-order database
//! (for changes the CLI or another process makes) and, for `haulmon serve`, one that follows the folder.
//! Neither grows with the number of clients.

pub mod alert_log;
pub mod bus;
pub mod fatigue;
mod fingerprint;
pub mod fleet;
mod follow;
pub mod guard;
pub mod routes;
pub mod series;
pub mod server;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::{Arc, Mutex, PoisonError, RwLock, Weak};
use std::time::{Duration, SystemTime};

use tokio::sync::watch;

use haulmon_engine::incident_store::{self, IncidentError, IncidentStore, Lines};
use haulmon_engine::orders::{OrderError, Store};
use haulmon_engine::sink::alerts::AlertRecord;

use crate::follow::{Follow, News};

pub use routes::DASHBOARD_HTML;
pub use server::Limits;

/// Why the feed cannot start.
#[derive(Debug, thiserror::Error)]
pub enum FeedError {
    #[error(
        "{0} is not a loopback address: give a token, not blank (--token, feed.token or \
         HAULMON_FEED_TOKEN), so that only holders of it can read and change work orders"
    )]
    NeedsToken(SocketAddr),
    #[error("{}: no segments.json (give a `haulmon replay` output folder)", .0.display())]
    NotAReplayFolder(PathBuf),
    #[error("cannot listen on {addr}: {source}")]
    Listen {
        addr: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot start the feed's runtime: {0}")]
    Runtime(#[source] std::io::Error),
    #[error("{}: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Orders(#[from] OrderError),
    #[error(transparent)]
    Incidents(#[from] IncidentError),
}

/// A token as given, or None where it is empty or only whitespace: such a token is no token (`?token=+`
/// would otherwise open everything).
pub fn given(token: Option<String>) -> Option<String> {
    token.filter(|t| !t.trim().is_empty())
}

/// The token rule: loopback needs none; any other address needs one (not empty, not only whitespace).
pub fn check_bind(bind: &SocketAddr, token: &Option<String>) -> Result<(), FeedError> {
    if !bind.ip().is_loopback() && given(token.clone()).is_none() {
        return Err(FeedError::NeedsToken(*bind));
    }
    Ok(())
}

/// The token from the environment (HAULMON_FEED_TOKEN) or the config; None when neither sets one.
pub fn token_from(config: &haulmon_core::config::Feed) -> Option<String> {
    given(std::env::var("HAULMON_FEED_TOKEN").ok()).or_else(|| given(Some(config.token.clone())))
}

/// What the feed shows, and where events enter it: shared by the routes and whatever produces events
/// (the daemon's engine, or the folder watcher of `haulmon serve`).
pub struct Feed {
    pub(crate) bus: bus::Bus,
    pub(crate) orders_db: PathBuf,
    pub(crate) alerts: alert_log::AlertLog,
    /// segments.json and segments.geojson as last reported.
    segments: RwLock<(Arc<str>, Arc<str>)>,
    /// The learned road network in force, GeoJSON (`segments.site = "learn"`; empty otherwise).
    roads: RwLock<Arc<str>>,
    /// The folder whose summary.json gives the frame fatigue (`GET /api/fatigue`).
    out_dir: PathBuf,
    /// `GET /api/fatigue`'s answer, from the newest summary.json (crate::fatigue).
    fatigue: RwLock<Arc<str>>,
    /// `GET /api/fleet`'s answer, from the same summary.json (crate::fleet).
    fleet: RwLock<Arc<str>>,
    /// `GET /api/view`'s answer: how the dashboard shows units and times ([`View`]).
    view: RwLock<Arc<str>>,
    /// The per-minute series of the folder's minutes.jsonl (`GET /api/series/...`).
    pub(crate) series: series::Series,
    /// How many passes either side of a grading the segment chart compares
    /// (`segments.verify_passes`, from the view).
    pub(crate) compare_passes: std::sync::atomic::AtomicU64,
    /// Wakes the order watcher at once (after a change made here) instead of at its next look.
    poke: Mutex<mpsc::Sender<()>>,
}

/// How often the series are read up to the end of minutes.jsonl without a request.
const SERIES_EVERY: Duration = Duration::from_secs(5);
/// How often the order watcher looks at the database for changes made by other processes.
const ORDERS_EVERY: Duration = Duration::from_millis(250);
const EMPTY_GEOJSON: &str = r#"{"type":"FeatureCollection","features":[]}"#;

impl Feed {
    /// A feed over the alerts in `out_dir/alerts.jsonl` and the orders in `orders_db` (created if
    /// absent), keeping `history` events for reconnecting clients. Starts the order watcher.
    pub fn new(out_dir: &Path, orders_db: &Path, history: usize) -> Result<Arc<Feed>, FeedError> {
        // Create the database (and its tables) up front so the first request finds it.
        let store = Store::open(orders_db)?;
        let incidents = IncidentStore::open(orders_db)?;
        let epoch = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map_or(0, |d| d.as_millis() as u64);
        let (tx, rx) = mpsc::channel();
        let feed = Arc::new(Feed {
            bus: bus::Bus::new(history, epoch),
            orders_db: orders_db.to_path_buf(),
            alerts: alert_log::AlertLog::new(&out_dir.join("alerts.jsonl")),
            segments: RwLock::new((Arc::from("[]"), Arc::from(EMPTY_GEOJSON))),
            roads: RwLock::new(Arc::from(EMPTY_GEOJSON)),
            out_dir: out_dir.to_path_buf(),
            fatigue: RwLock::new(Arc::from(fatigue::unavailable("no summary yet"))),
            fleet: RwLock::new(Arc::from(fleet::unavailable("no summary yet"))),
            view: RwLock::new(Arc::from(View::default().json())),
            series: series::Series::new(out_dir),
            compare_passes: std::sync::atomic::AtomicU64::new(View::default().compare_passes),
            poke: Mutex::new(tx),
        });
        feed.reload_summary();
        // The series read now and then every few seconds, off the requests' threads (a month's
        // minutes.jsonl takes a second or two at first), so that a chart does not wait for what the
        // file gained while nobody asked; each request reads what came since the last look.
        let warm = Arc::downgrade(&feed);
        std::thread::Builder::new()
            .name("feed-series".into())
            .spawn(move || loop {
                let Some(feed) = warm.upgrade() else { return };
                feed.series.catch_up();
                drop(feed);
                std::thread::sleep(SERIES_EVERY);
            })
            .map_err(FeedError::Runtime)?;
        let weak = Arc::downgrade(&feed);
        std::thread::Builder::new()
            .name("feed-orders".into())
            .spawn(move || watch_orders(weak, store, incidents, rx))
            .map_err(FeedError::Runtime)?;
        Ok(feed)
    }

    /// An alert the engine just wrote.
    pub fn publish_alert(&self, rec: &AlertRecord) {
        self.publish(
            "alert",
            serde_json::to_string(rec).expect("alert serialises"),
        );
    }

    /// An incident record the engine just wrote (its incidents.jsonl line), folded into the store
    /// already: a client that fetches the incident finds it.
    pub fn publish_incident(&self, line: String) {
        self.publish("incident", line);
    }

    /// Any other event: `kind` names it on the stream, `json` is one line of JSON.
    pub fn publish(&self, kind: &'static str, json: String) {
        self.bus.publish(kind, json);
    }

    /// A new segment report: served at once, and announced with a `segments` event (the dashboard then
    /// fetches the GeoJSON; the event itself stays small for the reconnect history). The frame fatigue
    /// is read again from the folder's summary.json, which the daemon writes with each report.
    pub fn set_segments(&self, json: String, geojson: String, segments: usize) {
        *self
            .segments
            .write()
            .unwrap_or_else(PoisonError::into_inner) = (Arc::from(json), Arc::from(geojson));
        self.reload_summary();
        self.publish("segments", format!("{{\"segments\":{segments}}}"));
    }

    /// Read the frame fatigue and the fleet table again from the folder's summary.json (each kept as it
    /// was when that cannot be read: a summary being replaced, a damaged one, which the log names).
    pub fn reload_summary(&self) {
        let text = match fatigue::read_summary(&self.out_dir) {
            Ok(Some(text)) => text,
            Ok(None) => return,
            Err(e) => {
                tracing::warn!("feed: {e}");
                return;
            }
        };
        let path = self.out_dir.join("summary.json");
        match fatigue::from_summary(&text) {
            Ok(t) => *self.fatigue.write().unwrap_or_else(PoisonError::into_inner) = Arc::from(t),
            Err(why) => tracing::warn!(
                "feed: {}",
                fatigue::FatigueError::NotASummary {
                    path: path.clone(),
                    why: why.0
                }
            ),
        }
        match fleet::from_summary(&text) {
            Ok(t) => *self.fleet.write().unwrap_or_else(PoisonError::into_inner) = Arc::from(t),
            Err(why) => tracing::warn!(
                "feed: {}",
                fatigue::FatigueError::NotASummary { path, why: why.0 }
            ),
        }
    }

    /// How the dashboard shows units and times (from the config of `haulmon serve` or the daemon).
    pub fn set_view(&self, view: &View) {
        *self.view.write().unwrap_or_else(PoisonError::into_inner) = Arc::from(view.json());
        self.compare_passes
            .store(view.compare_passes, std::sync::atomic::Ordering::Relaxed);
    }

    pub(crate) fn view(&self) -> Arc<str> {
        self.view
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    pub(crate) fn fleet(&self) -> Arc<str> {
        self.fleet
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    pub(crate) fn fatigue(&self) -> Arc<str> {
        self.fatigue
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// A road network learned and taken: served at once, and announced with a `roads` event that
    /// carries the roads in force and the changes (docs/FEED.md).
    pub fn set_roads(&self, geojson: String, roads: usize, changes: Vec<serde_json::Value>) {
        self.set_roads_quietly(geojson);
        let event = serde_json::json!({"roads": roads, "changes": changes});
        self.publish("roads", event.to_string());
    }

    /// The network in force at start (site.learned.geojson), without an event.
    pub fn set_roads_quietly(&self, geojson: String) {
        *self.roads.write().unwrap_or_else(PoisonError::into_inner) = Arc::from(geojson);
    }

    pub(crate) fn roads(&self) -> Arc<str> {
        self.roads
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    /// The work orders or incidents changed here (an action, or the engine's update): tell the streams now.
    pub fn orders_changed(&self) {
        let _ = self
            .poke
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .send(());
    }

    pub(crate) fn segments(&self) -> (Arc<str>, Arc<str>) {
        self.segments
            .read()
            .unwrap_or_else(PoisonError::into_inner)
            .clone()
    }

    pub(crate) fn orders_json(&self) -> Result<String, OrderError> {
        orders_text(&Store::open(&self.orders_db)?)
    }
}

fn orders_text(store: &Store) -> Result<String, OrderError> {
    Ok(serde_json::to_string(&store.all()?).expect("orders serialise"))
}

/// Incident actions streamed per look at the database: a burst beyond goes out on the next looks.
const ACTIONS_PER_LOOK: usize = 256;

/// One thread for all clients: SQLite's `data_version` tells when another connection (the API, the
/// daemon, `haulmon orders`, `haulmon incidents`) committed; then the order list goes out as an
/// `orders` event if it changed, and each incident action taken since the last look as an
/// `incident_action` event.
fn watch_orders(
    feed: Weak<Feed>,
    store: Store,
    incidents: IncidentStore,
    poke: mpsc::Receiver<()>,
) {
    let mut version = store.data_version().ok();
    let mut last = orders_text(&store).unwrap_or_default();
    // Actions from before this feed started are in `GET /api/incidents/ID`, not on the stream.
    let mut actions_seen = incidents.last_action_number().unwrap_or(0);
    let mut more_actions = false;
    loop {
        match poke.recv_timeout(ORDERS_EVERY) {
            Ok(()) | Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => return,
        }
        let Some(feed) = feed.upgrade() else { return };
        let now = store.data_version().ok();
        if now == version && !more_actions {
            continue;
        }
        if now != version {
            version = now;
            match orders_text(&store) {
                Ok(text) if text != last => {
                    feed.publish("orders", text.clone());
                    last = text;
                }
                Ok(_) => {}
                Err(e) => tracing::warn!("feed: work orders not read: {e}"),
            }
        }
        match incidents.actions_after(actions_seen, ACTIONS_PER_LOOK) {
            Ok(actions) => {
                more_actions = actions.len() == ACTIONS_PER_LOOK;
                for (n, id, action) in actions {
                    actions_seen = n;
                    feed.publish(
                        "incident_action",
                        incident_action_event(&incidents, &id, action),
                    );
                }
            }
            Err(e) => tracing::warn!("feed: incident actions not read: {e}"),
        }
    }
}

/// An `incident_action` event: the action and the incident as it stands after it (`GET
/// /api/incidents`' item), or without the incident when it cannot be read.
fn incident_action_event(
    store: &IncidentStore,
    id: &str,
    action: incident_store::Action,
) -> String {
    let incident = match store.get(id) {
        Ok(i) => serde_json::to_value(&i).expect("incident serialises"),
        Err(e) => {
            tracing::warn!(
                "feed: incident {} not read for its action: {e}",
                incident_store::shown(id)
            );
            serde_json::Value::Null
        }
    };
    serde_json::json!({"id": id, "action": action, "incident": incident}).to_string()
}

/// A running feed server; [`Running::stop`] ends it.
pub struct Running {
    pub addr: SocketAddr,
    stop: watch::Sender<bool>,
    task: tokio::task::JoinHandle<()>,
}

impl Running {
    /// Stop accepting, let requests in flight finish (5 s at most), end the event streams.
    pub async fn stop(self) {
        let _ = self.stop.send(true);
        let _ = self.task.await;
    }
}

/// Bind `bind` and serve `feed` on the runtime `rt` (the caller's; the server's tasks run there).
pub fn start(
    rt: &tokio::runtime::Handle,
    feed: Arc<Feed>,
    bind: SocketAddr,
    token: Option<String>,
    config: &haulmon_core::config::Feed,
) -> Result<Running, FeedError> {
    let token = given(token);
    check_bind(&bind, &token)?;
    let limits = Limits::from_config(config);
    let (stop, stopped) = watch::channel(false);
    let router = routes::router(
        feed,
        guard::Guard::new(token, &config.hosts),
        &limits,
        stopped.clone(),
    );
    start_router(rt, router, bind, limits, (stop, stopped))
}

/// Serve any router (the daemon's metrics too) with the same server, limits and shutdown, the same Host
/// check (`limits.hosts`) and the same response headers (routes::served).
pub fn start_router(
    rt: &tokio::runtime::Handle,
    router: axum::Router,
    bind: SocketAddr,
    limits: Limits,
    (stop, stopped): (watch::Sender<bool>, watch::Receiver<bool>),
) -> Result<Running, FeedError> {
    let listener = listen(rt, bind)?;
    let addr = listener
        .local_addr()
        .map_err(|source| FeedError::Listen { addr: bind, source })?;
    let router = routes::served(router, &limits.hosts);
    let task = rt.spawn(server::run(listener, router, limits, stopped));
    Ok(Running { addr, stop, task })
}

/// A listening socket with room for a burst of connections (the accept loop keeps up; the backlog only
/// has to hold what arrives between two accepts).
pub fn listen(
    rt: &tokio::runtime::Handle,
    bind: SocketAddr,
) -> Result<tokio::net::TcpListener, FeedError> {
    let _inside = rt.enter();
    let err = |source| FeedError::Listen { addr: bind, source };
    let socket = if bind.is_ipv4() {
        tokio::net::TcpSocket::new_v4()
    } else {
        tokio::net::TcpSocket::new_v6()
    }
    .map_err(err)?;
    socket.set_reuseaddr(true).map_err(err)?;
    socket.bind(bind).map_err(err)?;
    socket.listen(4096).map_err(err)
}

/// The runtime a feed runs on when the caller has none: two workers (the feed's work is small; the
/// blocking pool takes SQLite and file reads).
pub fn runtime() -> Result<tokio::runtime::Runtime, FeedError> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .max_blocking_threads(8)
        .thread_name("feed")
        .enable_all()
        .build()
        .map_err(FeedError::Runtime)
}

/// How the dashboard shows what it shows (`GET /api/view`): `units` `si` (kPa, t) or `us` (psi, short
/// tons) from `feed.units`, times in the site's `time_zone`, and the torsion limit it names.
#[derive(Debug, Clone, serde::Serialize)]
pub struct View {
    pub units: &'static str,
    pub time_zone: String,
    pub torsion_kpa: f64,
    /// The grading level G(n0) (`segments.grading_g_n0_m3`), 1e-6 m³: a line on the segment chart.
    pub grading_g_n0_e6_m3: f64,
    /// Passes either side of the last grading the segment card compares (`segments.verify_passes`).
    pub compare_passes: u64,
}

impl Default for View {
    fn default() -> Self {
        View::of(&haulmon_core::config::Config::default())
    }
}

impl View {
    pub fn of(config: &haulmon_core::config::Config) -> View {
        use haulmon_core::config::DisplayUnits;
        View {
            units: match config.display_units() {
                DisplayUnits::Us => "us",
                _ => "si",
            },
            time_zone: config.time_zone.clone(),
            torsion_kpa: config.thresholds.torsion_kpa,
            grading_g_n0_e6_m3: config.segments.grading_g_n0_m3 * 1e6,
            compare_passes: config.segments.verify_passes,
        }
    }

    fn json(&self) -> String {
        serde_json::to_string(self).expect("the view serialises")
    }
}

#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// A `haulmon replay` output folder (segments.json, segments.geojson, alerts.jsonl).
    pub out_dir: PathBuf,
    pub orders_db: PathBuf,
    pub bind: SocketAddr,
    pub token: Option<String>,
    pub config: haulmon_core::config::Feed,
    pub view: View,
}

/// Incident records a look found and has not passed on yet: folded into the store, then streamed, the
/// refused lines neither. Kept for the next look while the store cannot take them (a database error),
/// up to [`MAX_PENDING_LINES`].
#[derive(Default)]
struct PendingIncidents {
    news: Vec<News>,
}

/// Incident lines kept for a store that could not take them; beyond, the oldest are dropped (the
/// store gets them at the next `serve` start, which folds the log whole).
const MAX_PENDING_LINES: usize = 100_000;

impl PendingIncidents {
    fn lines(&self) -> usize {
        self.news.iter().map(|n| n.lines.len()).sum()
    }

    /// Fold what is pending into the store; then the lines it took go out as `incident` events, in
    /// order, and the refused ones are logged (file, line, problem), neither stored nor streamed.
    fn fold_and_publish(&mut self, feed: &Feed) {
        if self.news.is_empty() {
            return;
        }
        let groups: Vec<Lines<'_, Vec<u8>>> = self
            .news
            .iter()
            .map(|n| Lines {
                file: Some(n.file.as_path()),
                first_line: n.first_line,
                lines: &n.lines,
            })
            .collect();
        let folded = IncidentStore::open(&feed.orders_db).and_then(|mut s| s.fold_lines(&groups));
        let folded = match folded {
            Ok(f) => f,
            Err(e) => {
                tracing::warn!("feed: incidents not folded (tried again in a second): {e}");
                while self.lines() > MAX_PENDING_LINES && !self.news.is_empty() {
                    let dropped = self.news.remove(0);
                    tracing::warn!(
                        "feed: {} incident line(s) of {} from line {} not streamed; the next start \
                         folds them",
                        dropped.lines.len(),
                        dropped.file.display(),
                        dropped.first_line
                    );
                }
                return;
            }
        };
        folded.log_refused();
        let mut refused = folded.refused.iter().copied().peekable();
        let lines = std::mem::take(&mut self.news)
            .into_iter()
            .flat_map(|n| n.lines)
            .enumerate();
        for (i, line) in lines {
            if refused.next_if_eq(&i).is_some() {
                continue;
            }
            // Taken lines are UTF-8 (the store refuses any other); blank ones are nothing.
            match String::from_utf8(line) {
                Ok(text) if !text.trim().is_empty() => {
                    feed.publish_incident(text.trim().to_string())
                }
                _ => {}
            }
        }
    }
}

/// Where a folder watcher starts: taken by `serve` before it says it listens, so that whatever a
/// client appends after that is news, however late the watcher's thread first runs.
struct FolderStart {
    alerts: Follow,
    incidents: Follow,
    segments: Option<SystemTime>,
    summary: Option<SystemTime>,
}

fn modified(p: &Path) -> Option<SystemTime> {
    std::fs::metadata(p).and_then(|m| m.modified()).ok()
}

/// Follow a replay folder for `haulmon serve`: alerts appended to alerts.jsonl, incident records
/// appended to incidents.jsonl (folded into the store first) and rewritten segment reports (a replay
/// still running, or an old daemon's folder) become events, and a rewritten summary.json the frame
/// fatigue. One look a second, from `start`.
fn watch_folder(feed: Weak<Feed>, out: PathBuf, start: FolderStart) {
    let segments = out.join("segments.json");
    let summary = out.join("summary.json");
    let FolderStart {
        mut alerts,
        mut incidents,
        segments: mut seen_segments,
        summary: mut seen_summary,
    } = start;
    let mut pending = PendingIncidents::default();
    loop {
        let Some(feed) = feed.upgrade() else { return };
        let now = modified(&segments);
        if now != seen_segments {
            seen_segments = now;
            match load_segments(&out) {
                Ok((json, geo, n)) => feed.set_segments(json, geo, n),
                Err(e) => tracing::warn!("feed: {e}"),
            }
        }
        let now = modified(&summary);
        if now != seen_summary {
            seen_summary = now;
            feed.reload_summary();
        }
        for news in alerts.news() {
            for line in news.lines {
                let line = String::from_utf8_lossy(&line);
                if !line.trim().is_empty() {
                    feed.publish("alert", line.into_owned());
                }
            }
        }
        // Into the store before the event, so that a client that fetches the incident finds it (the
        // daemon that wrote them folds them too: records the store holds change nothing).
        pending.news.extend(incidents.news());
        pending.fold_and_publish(&feed);
        drop(feed);
        std::thread::sleep(Duration::from_secs(1));
    }
}

/// segments.json and segments.geojson in `out` (a replay's, or a daemon's last report) and the number of
/// segments.
pub fn load_segments(out: &Path) -> Result<(String, String, usize), FeedError> {
    let read = |name: &str| {
        let path = out.join(name);
        haulmon_engine::durable::read_regular_to_string(&path)
            .map_err(|source| FeedError::Read { path, source })
    };
    let json = read("segments.json")?;
    let n = serde_json::from_str::<serde_json::Value>(&json)
        .ok()
        .and_then(|v| v.as_array().map(Vec::len))
        .unwrap_or(0);
    Ok((json, read("segments.geojson")?, n))
}

/// `haulmon serve`: run the feed for a replay folder until SIGINT or SIGTERM. `ready` gets the bound
/// address (port 0 picks one).
pub fn serve(o: ServeOptions, ready: impl FnOnce(SocketAddr)) -> Result<(), FeedError> {
    check_bind(&o.bind, &o.token)?;
    if !o.out_dir.join("segments.json").exists() {
        return Err(FeedError::NotAReplayFolder(o.out_dir.clone()));
    }
    // Where the watcher starts, taken first, before the reports are read and the address goes out:
    // what is in the logs now is history, what a client appends once it knows the address is news.
    // (Taken in the watcher's thread, as before, a client that appended before that thread first ran
    // lost its lines: found as `streams_that_resume_and_never_read_share_the_history` timing out
    // under load.)
    let incidents_log = o.out_dir.join("incidents.jsonl");
    let from = FolderStart {
        alerts: Follow::from_end(&o.out_dir.join("alerts.jsonl"), false),
        incidents: Follow::from_end(&incidents_log, true),
        segments: modified(&o.out_dir.join("segments.json")),
        summary: modified(&o.out_dir.join("summary.json")),
    };
    let feed = Feed::new(&o.out_dir, &o.orders_db, o.config.event_history)?;
    feed.set_view(&o.view);
    let (json, geo, n) = load_segments(&o.out_dir)?;
    feed.set_segments(json, geo, n);
    // A replay with `segments.site = "learn"` wrote the road network it learned beside its segments.
    if let Ok(roads) =
        haulmon_engine::durable::read_regular_to_string(&o.out_dir.join("site.learned.geojson"))
    {
        feed.set_roads_quietly(roads);
    }
    // The folder's incidents into the store (a replay without --orders, a daemon's folder), the
    // refused lines logged as the watcher logs those it follows: the watcher goes on from where this
    // read.
    let folded = incident_store::fold_log(&o.orders_db, &incidents_log)?;
    folded.log_refused();
    if folded.records > 0 || folded.bad > 0 {
        tracing::info!(
            records = folded.records,
            incidents = folded.incidents,
            refused = folded.bad,
            "{} folded into {}",
            incidents_log.display(),
            o.orders_db.display()
        );
    }
    let (weak, out) = (Arc::downgrade(&feed), o.out_dir.clone());
    std::thread::Builder::new()
        .name("feed-folder".into())
        .spawn(move || watch_folder(weak, out, from))
        .map_err(FeedError::Runtime)?;
    let rt = runtime()?;
    // Every signal's handler in place before the address goes out: a client (a test) that signals as
    // soon as it reads it must not meet a default action (found as
    // `signals_other_than_int_and_term_leave_serve_running` failing under load: SIGHUP ended serve).
    let stop = rt.block_on(async {
        drop_other_signals();
        StopSignals::new()
    });
    let running = start(rt.handle(), feed, o.bind, o.token.clone(), &o.config)?;
    ready(running.addr);
    rt.block_on(async {
        stop.wait().await;
        tracing::info!("feed: stopping");
        running.stop().await;
    });
    Ok(())
}

/// Signals whose default action would end or suspend `serve` but that mean nothing to it: caught and
/// dropped, so that only SIGINT and SIGTERM stop it, as they do the daemon (docs/FEED.md). Found from
/// outside: SIGHUP, SIGUSR1 and SIGALRM killed it (129, 138, 142).
fn drop_other_signals() {
    use tokio::signal::unix::{signal, SignalKind};
    for raw in [
        libc::SIGHUP,
        libc::SIGUSR1,
        libc::SIGUSR2,
        libc::SIGALRM,
        libc::SIGQUIT,
        libc::SIGTSTP,
        libc::SIGTTIN,
        libc::SIGTTOU,
        libc::SIGPROF,
        libc::SIGVTALRM,
    ] {
        match signal(SignalKind::from_raw(raw)) {
            Ok(mut s) => {
                tokio::spawn(async move { while s.recv().await.is_some() {} });
            }
            Err(e) => tracing::warn!(signal = raw, "cannot catch this signal: {e}"),
        }
    }
}

/// SIGINT and SIGTERM, caught from when this is made (a signal stream takes its signal over at once).
struct StopSignals {
    int: Option<tokio::signal::unix::Signal>,
    term: Option<tokio::signal::unix::Signal>,
}

impl StopSignals {
    fn new() -> StopSignals {
        use tokio::signal::unix::{signal, SignalKind};
        let catch = |kind: SignalKind, name: &str| match signal(kind) {
            Ok(s) => Some(s),
            Err(e) => {
                tracing::warn!("cannot catch {name}: {e}");
                None
            }
        };
        StopSignals {
            int: catch(SignalKind::interrupt(), "SIGINT"),
            term: catch(SignalKind::terminate(), "SIGTERM"),
        }
    }

    /// Until either arrives.
    async fn wait(mut self) {
        async fn next(s: &mut Option<tokio::signal::unix::Signal>) {
            match s.as_mut() {
                Some(s) => {
                    s.recv().await;
                }
                None => std::future::pending::<()>().await,
            }
        }
        tokio::select! {
            _ = next(&mut self.int) => {}
            _ = next(&mut self.term) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The vendored uPlot is the release its README names (version, licence), and the page loads it
    /// from the feed before its own script.
    #[test]
    fn the_vendored_uplot_is_the_release_its_readme_names() {
        let readme = include_str!("vendor/uplot/README.md");
        assert!(routes::UPLOT_JS.starts_with("/*! https://github.com/leeoniya/uPlot (v1.6.32) */"));
        assert!(readme.contains("Version 1.6.32"));
        assert!(routes::UPLOT_LICENSE.starts_with("The MIT License (MIT)"));
        let html = routes::DASHBOARD_HTML;
        let (ours, theirs) = (
            html.find("/dashboard.js").unwrap(),
            html.find("/uplot.js").unwrap(),
        );
        assert!(theirs < ours, "uPlot loads before the page's script");
        // Nothing from elsewhere: no address but the SVG namespace's (a name, never fetched).
        let addresses = html.matches("http").count();
        assert_eq!(
            addresses,
            html.matches("\"http://www.w3.org/2000/svg\"").count()
        );
    }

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
        // Whitespace is no token (at 0bddbb9 it was one, and `?token=+` opened the feed).
        for blank in [" ", "\t", " \n ", "\u{3000}"] {
            assert!(check_bind(&any, &Some(blank.into())).is_err(), "{blank:?}");
        }
        assert!(check_bind(&local, &Some(" ".into())).is_ok());
    }

    /// The daemon's way in (`start`, with its `[feed]` section): a whitespace token off loopback is
    /// refused as if none were given, and on loopback the feed runs open, as without a token.
    #[test]
    fn the_daemon_refuses_a_blank_token_off_loopback() {
        let dir = tempfile::tempdir().unwrap();
        let rt = runtime().unwrap();
        let feed = Feed::new(dir.path(), &dir.path().join("o.sqlite"), 10).unwrap();
        let config = haulmon_core::config::Feed {
            token: "  ".into(),
            ..haulmon_core::config::Config::default().feed
        };
        let any: SocketAddr = "0.0.0.0:0".parse().unwrap();
        let refused = start(rt.handle(), feed.clone(), any, token_from(&config), &config);
        assert!(matches!(refused, Err(FeedError::NeedsToken(_))));
        let refused = start(rt.handle(), feed.clone(), any, Some(" ".into()), &config);
        assert!(matches!(refused, Err(FeedError::NeedsToken(_))));
        assert_eq!(token_from(&config), None);
    }

    /// The daemon's way in (`Feed::new` on its folder, `set_segments` after each report, which writes
    /// summary.json first): the frame fatigue is the folder's summary at the start and after each
    /// report; before any summary it says so.
    #[test]
    fn the_daemons_feed_serves_the_frame_fatigue_of_each_report() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("o.sqlite");
        let feed = Feed::new(dir.path(), &db, 10).unwrap();
        let v = |feed: &Feed| serde_json::from_str::<serde_json::Value>(&feed.fatigue()).unwrap();
        assert_eq!(v(&feed)["available"], false);
        assert_eq!(v(&feed)["reason"], "no summary yet");
        let summary = |damage: &str| {
            format!(
                r#"{{"frame_fatigue":{{"slope_m":3.0,"reference_range_kpa":17000.0,
                "reference_cycles":2000000.0,"min_range_kpa":1000.0,"damage_to_date":{damage},
                "on_segments":0.0,"off_segments":0.0,"sequence_ends":0.0,"spikes_left_out":0,
                "segments_ranked":0,"min_passes":20,"segments":[]}},"frame_fatigue_segments":[],
                "trucks":[{{"truck":"HT101","model":"793B","last_sample":"2019-07-01T00:00:00.000Z",
                "frame_fatigue":{{"damage_to_date":{damage},"rack":0.0,"pitch":{damage},"roll":0.0,
                "cycles":3.5,"per_day":[]}}}}]}}"#
            )
        };
        std::fs::write(
            dir.path().join("summary.json"),
            summary("1.2345678901234567e-5"),
        )
        .unwrap();
        let feed = Feed::new(dir.path(), &db, 10).unwrap();
        assert!(feed
            .fatigue()
            .contains("\"damage_to_date\":1.2345678901234567e-5"));
        assert_eq!(v(&feed)["trucks"][0]["truck"], "HT101");
        std::fs::write(dir.path().join("summary.json"), summary("0.5")).unwrap();
        feed.set_segments("[]".into(), EMPTY_GEOJSON.into(), 0);
        assert_eq!(v(&feed)["fleet"]["damage_to_date"], 0.5);
        // A damaged summary keeps the last good answer.
        std::fs::write(dir.path().join("summary.json"), "{\"frame_fa").unwrap();
        feed.set_segments("[]".into(), EMPTY_GEOJSON.into(), 0);
        assert_eq!(v(&feed)["fleet"]["damage_to_date"], 0.5);
    }

    /// The status of a plain request on a new connection (0 when none came).
    fn status(addr: SocketAddr, path: &str) -> u16 {
        use std::io::{Read, Write};
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let request =
            format!("GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n");
        let _ = s.write_all(request.as_bytes());
        let mut head = [0u8; 12];
        match s.read_exact(&mut head) {
            Ok(()) => std::str::from_utf8(&head[9..12]).unwrap().parse().unwrap(),
            Err(_) => 0,
        }
    }

    /// A connection that sends `request` `times` times and never reads an answer.
    fn pipeline_unread(addr: SocketAddr, request: &str, times: usize) -> std::net::TcpStream {
        use std::io::Write;
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        s.set_write_timeout(Some(Duration::from_millis(300)))
            .unwrap();
        let _ = s.write_all(request.repeat(times).as_bytes());
        s
    }

    /// [`pipeline_unread`] that holds one of the server's slots: opened again while the server refused
    /// it (503), as it does when the slot of a client that just left is not free yet (under load, CI
    /// saw the first check's connection still counted, and a slot freed after 1 ms, not 0.5 s).
    fn holding_unread(addr: SocketAddr, request: &str, times: usize) -> std::net::TcpStream {
        for _ in 0..100 {
            let s = pipeline_unread(addr, request, times);
            s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
            let mut head = [0u8; 12];
            match s.peek(&mut head) {
                Ok(12) if &head[9..12] == b"503" => {
                    drop(s);
                    std::thread::sleep(Duration::from_millis(20));
                }
                _ => return s,
            }
        }
        panic!("the server refused every connection");
    }

    /// How long until a new client is served (200) instead of refused (503), within `within`.
    fn served_again(addr: SocketAddr, within: Duration) -> Duration {
        let t = std::time::Instant::now();
        loop {
            match status(addr, "/small") {
                200 => return t.elapsed(),
                503 => {}
                other => panic!("answered {other}"),
            }
            assert!(t.elapsed() < within, "still refused after {within:?}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Any router served by `start_router` (the daemon's /metrics is one) gets the write timeout and the
    /// pipelining bound: clients that pipeline requests for a large answer and never read hold their
    /// slots for write_timeout_s, clients that pipeline small ones for max_pipelined answers (the header
    /// timeout, 30 s, is not what frees them).
    #[test]
    fn any_router_frees_the_slots_of_clients_that_do_not_read() {
        let rt = runtime().unwrap();
        let config = haulmon_core::config::Feed {
            max_connections: 2,
            write_timeout_s: 0.5,
            header_timeout_s: 30.0,
            max_pipelined: 8,
            ..haulmon_core::config::Config::default().feed
        };
        let large: Arc<str> = Arc::from("x".repeat(4 << 20));
        let router = axum::Router::new()
            .route(
                "/metrics",
                axum::routing::get(move || {
                    let body = large.to_string();
                    async move { body }
                }),
            )
            .route("/small", axum::routing::get(|| async { "ok" }));
        let bind: SocketAddr = "127.0.0.1:0".parse().unwrap();
        let limits = Limits::from_config(&config);
        let running =
            start_router(rt.handle(), router, bind, limits, watch::channel(false)).unwrap();
        let addr = running.addr;
        assert_eq!(status(addr, "/small"), 200);

        let large = "GET /metrics HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n";
        let unread: Vec<_> = (0..2).map(|_| holding_unread(addr, large, 20)).collect();
        assert_eq!(status(addr, "/small"), 503);
        let took = served_again(addr, Duration::from_secs(5));
        assert!(took >= Duration::from_millis(200), "freed after {took:?}");
        drop(unread);

        let small = "GET /small HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n";
        let unread: Vec<_> = (0..2).map(|_| holding_unread(addr, small, 200)).collect();
        served_again(addr, Duration::from_secs(5));
        // Each got the answers to max_pipelined + 1 requests, the last with `Connection: close`, and
        // then the end (a lingering close: no reset under the answers it had not read).
        for mut s in unread {
            use std::io::Read;
            s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
            let mut answers = String::new();
            s.read_to_string(&mut answers).unwrap();
            assert_eq!(answers.matches("HTTP/1.1 200").count(), 9, "{answers}");
            assert_eq!(answers.matches("connection: close").count(), 1, "{answers}");
        }
        rt.block_on(running.stop());
    }
}
