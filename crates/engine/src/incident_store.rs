//! Incidents for people: the records of incidents.jsonl folded into SQLite, one row per incident as it
//! stands, with who acknowledged or snoozed it (docs/FEED.md, "Incidents"). The tables live in the same
//! database file as the work orders (`--orders DB`), so that a road incident is shown with its segment's
//! order and one file holds what the crews act on.
//!
//! Folding is idempotent: a record is named by its incident's `id` and its `seq`, and one already in the
//! store changes nothing, so replaying the same logs again, a daemon's restart, or `haulmon serve` and
//! the daemon both folding one folder add no duplicate. The incident's row follows its newest record;
//! an older record arriving late is kept with the evidence but moves nothing.
//!
//! People act on an open incident: *acknowledge* (once; who and when) and *snooze* (hidden from the
//! default lists until a time at most [`MAX_SNOOZE_MS`] after the action). A later record that raises
//! its severity clears both, so that it shows again; a re-opened incident is a new id and starts clear.
//! Every action is kept in `incident_actions`, also after it was cleared. The times and the `by` name
//! follow the work orders' rules (`orders::check_time`, `orders::check_actor`).

use std::path::{Path, PathBuf};

use rusqlite::{params, Connection, OptionalExtension, Transaction, TransactionBehavior};
use serde::{Deserialize, Serialize};

use crate::incidents::Cause;
use crate::orders::{self, OrderError};
use crate::sink::rotated::RotatedLog;

/// The longest snooze: 30 days after the action's time. An incident hidden for longer is one nobody
/// will look at again; close the cause instead.
pub const MAX_SNOOZE_MS: i64 = 30 * DAY_MS;

/// How far past the later of the wall clock and the incident's last step (its opening, its last record,
/// its last action) an action may be dated, as for the work orders: a tablet's clock may run ahead, but
/// an action dated in 9999 would refuse every later one as "before" it.
pub const AHEAD_MS: i64 = DAY_MS;

const DAY_MS: i64 = 86_400_000;

/// The most incidents one list gives (`limit`), and when none is asked for.
pub const MAX_LIST: usize = 1000;
pub const DEFAULT_LIST: usize = 100;

#[derive(Debug, thiserror::Error)]
pub enum IncidentError {
    #[error("incident database {path}: {source}")]
    Db {
        path: String,
        #[source]
        source: rusqlite::Error,
    },
    #[error("{}: {source}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The id as asked for; its message gives it as is when it could be an id, else escaped and cut
    /// short ([`shown`]).
    #[error("no incident {}", shown_id(.0))]
    NotFound(String),
    #[error("incident {} is closed; {action} needs an open incident", shown_id(.id))]
    Closed { id: String, action: &'static str },
    #[error(
        "incident {} was acknowledged at {}{}",
        shown_id(.id),
        utc(*at_ms),
        by.as_deref().map_or(String::new(), |b| format!(" by {b}"))
    )]
    AlreadyAcknowledged {
        id: String,
        at_ms: i64,
        by: Option<String>,
    },
    #[error("time {0} ms is not a time between 1970 and 9999 (milliseconds since 1970-01-01 UTC)")]
    BadTime(i64),
    #[error("`by` {0}")]
    BadActor(&'static str),
    /// An action dated before the incident opened, or before its last action.
    #[error(
        "incident {}: {action} at {} is before the incident {what} at {}",
        shown_id(.id),
        utc(*at_ms),
        utc(*before_ms)
    )]
    BeforeTimeline {
        id: String,
        action: &'static str,
        at_ms: i64,
        what: &'static str,
        before_ms: i64,
    },
    #[error(
        "incident {}: {action} at {} is more than a day ahead of the clock and of the incident's \
         last step (latest {})",
        shown_id(.id),
        utc(*at_ms),
        utc(*latest_ms)
    )]
    TooFarAhead {
        id: String,
        action: &'static str,
        at_ms: i64,
        latest_ms: i64,
    },
    #[error(
        "incident {}: snooze until {} must be after the snooze ({}) and at most 30 days after it",
        shown_id(.id),
        utc(*until_ms),
        utc(*at_ms)
    )]
    BadUntil {
        id: String,
        at_ms: i64,
        until_ms: i64,
    },
    #[error(
        "incident database {path} has incident schema version {found}; this haulmon knows up to \
         {known}"
    )]
    UnknownSchema {
        path: String,
        found: i64,
        known: i64,
    },
    /// Reading the work orders a road incident links to.
    #[error(transparent)]
    Orders(#[from] OrderError),
}

/// A time in a message, to the millisecond, as the records and `at_ms` give it: two times in one second
/// would otherwise read the same ("at 12:17:08Z is before … at 12:17:08Z").
fn utc(ms: i64) -> String {
    haulmon_core::time::format_utc_ms(ms)
}

/// The longest text of a request or a file that a message repeats; longer is cut short with `…`.
pub const SHOWN_CHARS: usize = 64;

/// An id in a message: as is when it could be one ([`check_id`]), else [`shown`].
fn shown_id(id: &str) -> String {
    match check_id(id) {
        Ok(()) => id.to_string(),
        Err(_) => shown(id),
    }
}

/// `text` as a message may repeat it: quoted, each control, invisible or direction-changing character
/// (`orders::invisible`) and each quote or backslash escaped as Rust does (`\u{202e}`), and at most
/// [`SHOWN_CHARS`] characters of it, so that an id of a request or a line of a file cannot turn an
/// error message (a terminal, a log, the dashboard) around or make it any length.
pub fn shown(text: &str) -> String {
    let mut out = String::from("\"");
    for (n, c) in text.chars().enumerate() {
        if n == SHOWN_CHARS {
            out.push('…');
            break;
        }
        if c.is_control() || orders::invisible(c) || c == '"' || c == '\\' {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out.push('"');
    out
}

/// What an incident's severity weighs: a record that raises it shows the incident again.
fn rank(severity: &str) -> u8 {
    match severity {
        "critical" => 2,
        "warning" => 1,
        _ => 0,
    }
}

/// A cause by its name (`road`, `load`, `truck`, `sensor`).
pub fn parse_cause(s: &str) -> Option<Cause> {
    Cause::ALL.into_iter().find(|c| c.as_str() == s)
}

/// Which incidents a list gives, by state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum StateFilter {
    #[default]
    Open,
    Closed,
    All,
}

impl StateFilter {
    pub fn parse(s: &str) -> Option<StateFilter> {
        Some(match s {
            "open" => StateFilter::Open,
            "closed" => StateFilter::Closed,
            "all" => StateFilter::All,
            _ => return None,
        })
    }
}

/// Who looks: the grader crews see the road, maintenance the trucks and their sensors, the dispatcher
/// everything at warning or above.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum View {
    Grader,
    Maintenance,
    Dispatcher,
}

impl View {
    pub fn parse(s: &str) -> Option<View> {
        Some(match s {
            "grader" => View::Grader,
            "maintenance" => View::Maintenance,
            "dispatcher" => View::Dispatcher,
            _ => return None,
        })
    }
}

/// A list's filters. The default: open incidents that are not snoozed, every cause, 100 at most.
#[derive(Debug, Clone)]
pub struct Query {
    pub cause: Option<Cause>,
    pub state: StateFilter,
    pub view: Option<View>,
    /// Give snoozed incidents too.
    pub snoozed: bool,
    /// 1 to [`MAX_LIST`].
    pub limit: usize,
}

impl Default for Query {
    fn default() -> Self {
        Query {
            cause: None,
            state: StateFilter::Open,
            view: None,
            snoozed: false,
            limit: DEFAULT_LIST,
        }
    }
}

/// An incident as the store holds it (the fields of its newest record, and what people did).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StoredIncident {
    pub id: String,
    pub cause: String,
    pub kind: String,
    pub severity: String,
    /// `open` or `closed`.
    pub state: String,
    pub truck: Option<String>,
    pub segment: Option<u32>,
    pub route: Option<String>,
    pub index: Option<u64>,
    pub opened: String,
    pub opened_ms: i64,
    pub last: String,
    pub last_ms: i64,
    pub closed: Option<String>,
    pub closed_ms: Option<i64>,
    pub alerts_total: u64,
    pub reason: String,
    /// The newest record's `seq`.
    pub seq: u32,
    pub acknowledged_ms: Option<i64>,
    pub acknowledged_by: Option<String>,
    pub snoozed_until_ms: Option<i64>,
    pub snoozed_by: Option<String>,
    /// Snoozed now: hidden from the default lists (`snoozed_until_ms` is ahead of the clock).
    pub snoozed: bool,
    /// A road incident's link to its segment's active work order (its id; null without one, and for
    /// the other causes).
    pub work_order: Option<i64>,
}

/// One person's action on an incident, from the audit trail.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Action {
    /// `ack` or `snooze`.
    pub action: String,
    pub at_ms: i64,
    pub at: String,
    pub by: Option<String>,
    pub until_ms: Option<i64>,
}

/// What a fold did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Folded {
    /// Records new to the store.
    pub records: usize,
    /// Incidents new to the store.
    pub incidents: usize,
    /// Records it held already (a replay again, a restart).
    pub known: usize,
    /// Lines that are no incident record (damaged, or out of bounds), refused: counted, neither stored
    /// nor streamed; the first one's problem (`FILE: line N: problem`).
    pub bad: usize,
    pub first_bad: Option<String>,
    /// The refused lines' positions in the lines given to [`IncidentStore::fold_lines`] (0 = the
    /// first), every one: what a caller must not pass on (the feed's `incident` events).
    pub refused: Vec<usize>,
    /// The first [`BAD_LINES_KEPT`] refused lines, where and why, for the log.
    pub bad_lines: Vec<BadLine>,
}

/// Refused lines a [`Folded`] describes one by one (the rest are counted in `bad`).
pub const BAD_LINES_KEPT: usize = 20;

/// A line of incidents.jsonl the store refused: the file (None for lines not read from one), its line
/// number (from 1) and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BadLine {
    pub file: Option<PathBuf>,
    pub line: u64,
    pub problem: String,
}

impl std::fmt::Display for BadLine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match &self.file {
            Some(file) => write!(
                f,
                "{}: line {}: {}",
                file.display(),
                self.line,
                self.problem
            ),
            None => write!(f, "line {}: {}", self.line, self.problem),
        }
    }
}

impl Folded {
    /// Log each refused line (at most [`BAD_LINES_KEPT`], then how many more), one warning each: the
    /// one wording for a log folded at a start and for the lines followed after.
    pub fn log_refused(&self) {
        for b in &self.bad_lines {
            tracing::warn!("incident record refused: {b}");
        }
        if self.bad > self.bad_lines.len() {
            tracing::warn!(
                "incident records refused: {} more line(s) not shown ({} in all)",
                self.bad - self.bad_lines.len(),
                self.bad
            );
        }
    }
}

/// The most bytes one incidents.jsonl line may have. The engine's records hold at most 20 pieces of
/// evidence of each kind (`more` counts the rest), their trucks and their segments: a few KiB, tens of
/// KiB for a month-long incident on a large network.
pub const MAX_RECORD_BYTES: usize = 1 << 20;
/// The most bytes of an `id`: the engine's are `{site}-{cause}-{kind}-{subject}[-{strut}]-{opened_ms}`,
/// about 45 bytes besides the site id and the truck's name.
pub const MAX_ID_BYTES: usize = 256;
/// The most bytes of a `reason`: the engine's sentences are under 300 bytes (a road incident lists
/// its alerts by kind, at most ten kinds).
pub const MAX_REASON_BYTES: usize = 4096;
/// The most bytes of the other names a record carries (`truck`, `route`).
pub const MAX_NAME_BYTES: usize = 128;

/// The fields of an incidents.jsonl record the store keeps (docs/INCIDENTS.md); the rest stays in the
/// record's text.
#[derive(Debug, Deserialize)]
struct Line {
    id: String,
    seq: u32,
    change: String,
    at_ms: i64,
    cause: String,
    kind: String,
    severity: String,
    truck: Option<String>,
    segment: Option<u32>,
    route: Option<String>,
    index: Option<u64>,
    opened: String,
    last: String,
    closed: Option<String>,
    alerts_total: u64,
    reason: String,
}

/// Why a line of incidents.jsonl is not an incident record the store takes. The messages repeat
/// what the line holds only through [`shown`] (escaped, cut short).
#[derive(Debug, thiserror::Error)]
pub enum BadRecord {
    #[error("not an incident record: {0}")]
    Json(String),
    #[error("not UTF-8 text")]
    NotUtf8,
    #[error("{bytes} bytes, more than {max} for one record")]
    RecordTooLong { bytes: usize, max: usize },
    #[error("`{field}` {} is not an RFC 3339 time between 1970 and 9999", shown(.text))]
    Time { field: &'static str, text: String },
    #[error("`at_ms` {0} is not a time between 1970 and 9999 (milliseconds since 1970-01-01 UTC)")]
    AtMs(i64),
    #[error("`{field}` {} is not one of {known}", shown(.value))]
    Value {
        field: &'static str,
        value: String,
        known: &'static str,
    },
    #[error("`kind` {} is not a kind of cause {cause}", shown(.kind))]
    Kind { kind: String, cause: String },
    #[error(
        "`id` {} must be 1 to {MAX_ID_BYTES} bytes without a slash, a control or invisible character, or a space at either end",
        shown(.0)
    )]
    Id(String),
    #[error("`{field}` is {bytes} bytes, more than {max}")]
    TooLong {
        field: &'static str,
        bytes: usize,
        max: usize,
    },
    #[error("`{field}` {} holds control, invisible or direction-changing characters", shown(.text))]
    Unprintable { field: &'static str, text: String },
    #[error("record {}#{seq} differs from the one stored under that id and seq (a record never changes)", shown_id(.id))]
    Conflict { id: String, seq: u32 },
}

/// The message of a JSON error, cut short (serde repeats the value it did not expect, whole).
fn json_problem(e: &serde_json::Error) -> String {
    let text = e.to_string();
    match text.char_indices().nth(200) {
        Some((i, _)) => format!("{}…", &text[..i]),
        None => text,
    }
}

fn ms_of(field: &'static str, text: &str) -> Result<i64, BadRecord> {
    let bad = || BadRecord::Time {
        field,
        text: text.to_string(),
    };
    let ms = haulmon_core::time::parse_rfc3339_ms(text).ok_or_else(bad)?;
    orders::check_time(ms).map_err(|_| bad())?;
    Ok(ms)
}

/// An `id` as the engine makes them from the config's site and equipment ids
/// (`haulmon_core::text::name_problem`: any script, no slash, no control or invisible character):
/// 1 to [`MAX_ID_BYTES`] bytes without a slash (it is a path segment of `/api/incidents/ID`), a control,
/// an invisible or direction-changing character, or a space at either end.
fn check_id(id: &str) -> Result<(), BadRecord> {
    let hidden = |c: char| c == '/' || c.is_control() || orders::invisible(c);
    if id.is_empty() || id.len() > MAX_ID_BYTES || id.trim() != id || id.chars().any(hidden) {
        return Err(BadRecord::Id(id.to_string()));
    }
    Ok(())
}

/// A text of a record (a name, the reason): at most `max` bytes, no control, invisible or
/// direction-changing character (the `by` rule, `orders::invisible`).
fn check_text(field: &'static str, text: &str, max: usize) -> Result<(), BadRecord> {
    if text.len() > max {
        return Err(BadRecord::TooLong {
            field,
            bytes: text.len(),
            max,
        });
    }
    if text.chars().any(|c| c.is_control() || orders::invisible(c)) {
        return Err(BadRecord::Unprintable {
            field,
            text: text.to_string(),
        });
    }
    Ok(())
}

/// Whether `kind` is one of `cause`'s kinds (docs/INCIDENTS.md).
fn kind_of(cause: Cause, kind: &str) -> bool {
    use crate::analyze::sensor_health::SensorFault;
    use crate::incidents::Kind;
    [
        Kind::RoughSegment,
        Kind::Overload,
        Kind::OffCentreLoad,
        Kind::StrutBias,
    ]
    .into_iter()
    .chain(SensorFault::ALL.into_iter().map(Kind::Sensor))
    .any(|k| k.cause() == cause && k.as_str() == kind)
}

/// A line of incidents.jsonl as the store takes it, with its times in ms.
struct Parsed {
    line: Line,
    opened_ms: i64,
    last_ms: i64,
    closed_ms: Option<i64>,
}

fn parse_line(text: &str) -> Result<Parsed, BadRecord> {
    if text.len() > MAX_RECORD_BYTES {
        return Err(BadRecord::RecordTooLong {
            bytes: text.len(),
            max: MAX_RECORD_BYTES,
        });
    }
    let line: Line = serde_json::from_str(text).map_err(|e| BadRecord::Json(json_problem(&e)))?;
    let bad = |field: &'static str, value: &str, known: &'static str| BadRecord::Value {
        field,
        value: value.to_string(),
        known,
    };
    check_id(&line.id)?;
    if !matches!(line.change.as_str(), "opened" | "updated" | "closed") {
        return Err(bad("change", &line.change, "opened, updated, closed"));
    }
    let Some(cause) = parse_cause(&line.cause) else {
        return Err(bad("cause", &line.cause, "road, load, truck, sensor"));
    };
    if !kind_of(cause, &line.kind) {
        return Err(BadRecord::Kind {
            kind: line.kind.clone(),
            cause: line.cause.clone(),
        });
    }
    if !matches!(line.severity.as_str(), "info" | "warning" | "critical") {
        return Err(bad("severity", &line.severity, "info, warning, critical"));
    }
    orders::check_time(line.at_ms).map_err(|_| BadRecord::AtMs(line.at_ms))?;
    if let Some(t) = &line.truck {
        check_text("truck", t, MAX_NAME_BYTES)?;
    }
    if let Some(r) = &line.route {
        check_text("route", r, MAX_NAME_BYTES)?;
    }
    check_text("reason", &line.reason, MAX_REASON_BYTES)?;
    Ok(Parsed {
        opened_ms: ms_of("opened", &line.opened)?,
        last_ms: ms_of("last", &line.last)?,
        closed_ms: line
            .closed
            .as_deref()
            .map(|c| ms_of("closed", c))
            .transpose()?,
        line,
    })
}

/// The schema, as ordered steps: step `i` takes the incident tables from version i to i + 1. The version
/// is kept in `incident_schema` (the file's `user_version` is the work orders'). Append a step for each
/// change; never edit one.
const MIGRATIONS: &[&str] = &["
CREATE TABLE IF NOT EXISTS incidents (
    id TEXT PRIMARY KEY,
    cause TEXT NOT NULL,
    kind TEXT NOT NULL,
    severity TEXT NOT NULL,
    state TEXT NOT NULL,
    truck TEXT,
    segment INTEGER,
    route TEXT,
    segment_index INTEGER,
    opened_ms INTEGER NOT NULL,
    last_ms INTEGER NOT NULL,
    closed_ms INTEGER,
    alerts_total INTEGER NOT NULL,
    reason TEXT NOT NULL,
    last_seq INTEGER NOT NULL,
    last_record TEXT NOT NULL,
    acknowledged_ms INTEGER,
    acknowledged_by TEXT,
    snoozed_until_ms INTEGER,
    snoozed_by TEXT
);
CREATE INDEX IF NOT EXISTS incidents_by_state ON incidents (state, cause);
CREATE TABLE IF NOT EXISTS incident_records (
    incident_id TEXT NOT NULL,
    seq INTEGER NOT NULL,
    change TEXT NOT NULL,
    at_ms INTEGER NOT NULL,
    record TEXT NOT NULL,
    PRIMARY KEY (incident_id, seq)
);
CREATE TABLE IF NOT EXISTS incident_actions (
    incident_id TEXT NOT NULL REFERENCES incidents(id),
    action TEXT NOT NULL,
    at_ms INTEGER NOT NULL,
    actor TEXT,
    until_ms INTEGER
);
CREATE INDEX IF NOT EXISTS incident_actions_by_id ON incident_actions (incident_id);
"];

fn migrate(conn: &mut Connection, path: &str) -> Result<(), IncidentError> {
    let db = |source| IncidentError::Db {
        path: path.to_string(),
        source,
    };
    let known = MIGRATIONS.len() as i64;
    let version = |c: &Connection| -> rusqlite::Result<i64> {
        let has: bool = c.query_row(
            "SELECT COUNT(*) > 0 FROM sqlite_master WHERE type = 'table' AND name = 'incident_schema'",
            [],
            |r| r.get(0),
        )?;
        if !has {
            return Ok(0);
        }
        c.query_row(
            "SELECT COALESCE(MAX(version), 0) FROM incident_schema",
            [],
            |r| r.get(0),
        )
    };
    if version(conn).map_err(db)? == known {
        return Ok(());
    }
    loop {
        let tx = conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(db)?;
        let found = version(&tx).map_err(db)?;
        if !(0..=known).contains(&found) {
            return Err(IncidentError::UnknownSchema {
                path: path.to_string(),
                found,
                known,
            });
        }
        if found == known {
            return Ok(());
        }
        tx.execute_batch(MIGRATIONS[found as usize]).map_err(db)?;
        tx.execute_batch(
            "CREATE TABLE IF NOT EXISTS incident_schema (version INTEGER NOT NULL);
             DELETE FROM incident_schema;",
        )
        .map_err(db)?;
        tx.execute(
            "INSERT INTO incident_schema (version) VALUES (?1)",
            [found + 1],
        )
        .map_err(db)?;
        tx.commit().map_err(db)?;
    }
}

const SELECT: &str =
    "SELECT id, cause, kind, severity, state, truck, segment, route, segment_index,
        opened_ms, last_ms, closed_ms, alerts_total, reason, last_seq, acknowledged_ms,
        acknowledged_by, snoozed_until_ms, snoozed_by
    FROM incidents";

/// An action from its four columns (action, at_ms, actor, until_ms) from column `first` on.
fn action_row(r: &rusqlite::Row<'_>, first: usize) -> rusqlite::Result<Action> {
    let at_ms: i64 = r.get(first + 1)?;
    Ok(Action {
        action: r.get(first)?,
        at_ms,
        at: haulmon_core::time::format_utc_ms(at_ms),
        by: r.get(first + 2)?,
        until_ms: r.get(first + 3)?,
    })
}

fn incident_row(r: &rusqlite::Row<'_>, now_ms: i64) -> rusqlite::Result<StoredIncident> {
    let opened_ms: i64 = r.get(9)?;
    let last_ms: i64 = r.get(10)?;
    let closed_ms: Option<i64> = r.get(11)?;
    let snoozed_until_ms: Option<i64> = r.get(17)?;
    Ok(StoredIncident {
        id: r.get(0)?,
        cause: r.get(1)?,
        kind: r.get(2)?,
        severity: r.get(3)?,
        state: r.get(4)?,
        truck: r.get(5)?,
        segment: r.get(6)?,
        route: r.get(7)?,
        index: r.get(8)?,
        opened: haulmon_core::time::format_utc_ms(opened_ms),
        opened_ms,
        last: haulmon_core::time::format_utc_ms(last_ms),
        last_ms,
        closed: closed_ms.map(haulmon_core::time::format_utc_ms),
        closed_ms,
        alerts_total: r.get::<_, i64>(12)? as u64,
        reason: r.get(13)?,
        seq: r.get(14)?,
        acknowledged_ms: r.get(15)?,
        acknowledged_by: r.get(16)?,
        snoozed_until_ms,
        snoozed_by: r.get(18)?,
        snoozed: snoozed_until_ms.is_some_and(|u| u > now_ms),
        work_order: None,
    })
}

fn now_ms() -> i64 {
    jiff::Timestamp::now().as_millisecond()
}

/// Lines of incidents.jsonl to fold, with where they come from: `file` (None for lines made in
/// memory) and the number of the first (from 1).
pub struct Lines<'a, S> {
    pub file: Option<&'a Path>,
    pub first_line: u64,
    pub lines: &'a [S],
}

/// The incident tables of a work-order database.
pub struct IncidentStore {
    conn: Connection,
    path: String,
    file: PathBuf,
}

/// An action people take, with what it checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Act {
    Acknowledge,
    /// Snooze until this time (ms).
    Snooze {
        until_ms: i64,
    },
}

impl Act {
    fn name(self) -> &'static str {
        match self {
            Act::Acknowledge => "acknowledge",
            Act::Snooze { .. } => "snooze",
        }
    }
}

impl IncidentStore {
    /// Open (and create, or bring up to date) the incident tables in `path`.
    pub fn open(path: &Path) -> Result<IncidentStore, IncidentError> {
        let p = path.display().to_string();
        let db = |source| IncidentError::Db {
            path: p.clone(),
            source,
        };
        let mut conn = Connection::open(path).map_err(db)?;
        // As the work orders: WAL, so that readers never block the writer, and a writer waits for
        // another's short transaction (the daemon folds while `serve` or the CLI records an action).
        conn.pragma_update(None, "journal_mode", "WAL")
            .map_err(db)?;
        conn.busy_timeout(std::time::Duration::from_secs(10))
            .map_err(db)?;
        migrate(&mut conn, &p)?;
        Ok(IncidentStore {
            conn,
            path: p,
            file: path.to_path_buf(),
        })
    }

    fn db(&self, source: rusqlite::Error) -> IncidentError {
        IncidentError::Db {
            path: self.path.clone(),
            source,
        }
    }

    /// Fold incidents.jsonl lines (one record each) into the store, in one transaction. A record it
    /// holds already (same `id` and `seq`) changes nothing; a line that is no record is counted and
    /// refused (numbered from 1 in its message).
    pub fn fold<S: AsRef<[u8]>>(&mut self, lines: &[S]) -> Result<Folded, IncidentError> {
        self.fold_lines(&[Lines {
            file: None,
            first_line: 1,
            lines,
        }])
    }

    /// [`IncidentStore::fold`] for lines read from files: each group names its file and the number of
    /// its first line, so that a refused line is reported where it is. One transaction for all;
    /// `Folded::refused` numbers the lines across the groups, in order.
    pub fn fold_lines<S: AsRef<[u8]>>(
        &mut self,
        groups: &[Lines<'_, S>],
    ) -> Result<Folded, IncidentError> {
        let path = self.path.clone();
        let db = |source| IncidentError::Db {
            path: path.clone(),
            source,
        };
        let mut done = Folded::default();
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(db)?;
        let mut at = 0;
        for group in groups {
            for (n, text) in group.lines.iter().enumerate() {
                let index = at + n;
                let text = std::str::from_utf8(text.as_ref()).map(str::trim);
                if text.is_ok_and(str::is_empty) {
                    continue;
                }
                let refuse = |done: &mut Folded, why: BadRecord| {
                    let bad = BadLine {
                        file: group.file.map(Path::to_path_buf),
                        line: group.first_line + n as u64,
                        problem: why.to_string(),
                    };
                    done.bad += 1;
                    done.refused.push(index);
                    done.first_bad.get_or_insert_with(|| bad.to_string());
                    if done.bad_lines.len() < BAD_LINES_KEPT {
                        done.bad_lines.push(bad);
                    }
                };
                let p = match text.map_err(|_| BadRecord::NotUtf8).and_then(parse_line) {
                    Ok(p) => p,
                    Err(why) => {
                        refuse(&mut done, why);
                        continue;
                    }
                };
                let text = text.unwrap_or_default();
                match fold_one(&tx, &p, text).map_err(db)? {
                    Fold::Known => done.known += 1,
                    Fold::Conflict => refuse(
                        &mut done,
                        BadRecord::Conflict {
                            id: p.line.id.clone(),
                            seq: p.line.seq,
                        },
                    ),
                    Fold::NewRecord => done.records += 1,
                    Fold::NewIncident => {
                        done.records += 1;
                        done.incidents += 1;
                    }
                }
            }
            at += group.lines.len();
        }
        tx.commit().map_err(db)?;
        Ok(done)
    }

    /// The incidents `q` picks: most severe first, then the latest evidence first; and how many
    /// matched before the limit.
    pub fn list(&self, q: &Query) -> Result<(Vec<StoredIncident>, usize), IncidentError> {
        let now = now_ms();
        let mut clauses: Vec<String> = Vec::new();
        let mut args: Vec<rusqlite::types::Value> = Vec::new();
        match q.state {
            StateFilter::Open => clauses.push("state = 'open'".into()),
            StateFilter::Closed => clauses.push("state = 'closed'".into()),
            StateFilter::All => {}
        }
        if let Some(c) = q.cause {
            args.push(c.as_str().to_string().into());
            clauses.push(format!("cause = ?{}", args.len()));
        }
        match q.view {
            Some(View::Grader) => clauses.push("cause = 'road'".into()),
            Some(View::Maintenance) => clauses.push("cause IN ('truck', 'sensor')".into()),
            Some(View::Dispatcher) => clauses.push("severity IN ('warning', 'critical')".into()),
            None => {}
        }
        if !q.snoozed {
            args.push(now.into());
            clauses.push(format!(
                "(snoozed_until_ms IS NULL OR snoozed_until_ms <= ?{})",
                args.len()
            ));
        }
        let filter = if clauses.is_empty() {
            String::new()
        } else {
            format!(" WHERE {}", clauses.join(" AND "))
        };
        let matched: i64 = self
            .conn
            .query_row(
                &format!("SELECT COUNT(*) FROM incidents{filter}"),
                rusqlite::params_from_iter(args.iter()),
                |r| r.get(0),
            )
            .map_err(|e| self.db(e))?;
        args.push((q.limit.clamp(1, MAX_LIST) as i64).into());
        let sql = format!(
            "{SELECT}{filter} ORDER BY CASE severity WHEN 'critical' THEN 2 WHEN 'warning' THEN 1 \
             ELSE 0 END DESC, last_ms DESC, id LIMIT ?{}",
            args.len()
        );
        let mut st = self.conn.prepare(&sql).map_err(|e| self.db(e))?;
        let rows = st
            .query_map(rusqlite::params_from_iter(args.iter()), |r| {
                incident_row(r, now)
            })
            .map_err(|e| self.db(e))?;
        let mut list = rows
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| self.db(e))?;
        self.link_orders(&mut list)?;
        Ok((list, matched as usize))
    }

    /// One incident.
    pub fn get(&self, id: &str) -> Result<StoredIncident, IncidentError> {
        let mut i = self.get_unlinked(&self.conn, id)?;
        self.link_orders(std::slice::from_mut(&mut i))?;
        Ok(i)
    }

    fn get_unlinked(&self, conn: &Connection, id: &str) -> Result<StoredIncident, IncidentError> {
        let now = now_ms();
        conn.query_row(&format!("{SELECT} WHERE id = ?1"), [id], |r| {
            incident_row(r, now)
        })
        .optional()
        .map_err(|e| self.db(e))?
        .ok_or_else(|| IncidentError::NotFound(id.to_string()))
    }

    /// Road incidents get their segment's active work order (open, acknowledged or done).
    fn link_orders(&self, list: &mut [StoredIncident]) -> Result<(), IncidentError> {
        if !list
            .iter()
            .any(|i| i.cause == "road" && i.segment.is_some())
        {
            return Ok(());
        }
        let orders = orders::Store::open(&self.file)?.all()?;
        for i in list.iter_mut().filter(|i| i.cause == "road") {
            i.work_order = i.segment.and_then(|s| {
                orders
                    .iter()
                    .filter(|o| o.segment == s as usize && o.state.active())
                    .map(|o| o.id)
                    .max()
            });
        }
        Ok(())
    }

    /// An incident's records, by `seq`, as incidents.jsonl has them (JSON text).
    pub fn records(&self, id: &str) -> Result<Vec<String>, IncidentError> {
        let mut st = self
            .conn
            .prepare("SELECT record FROM incident_records WHERE incident_id = ?1 ORDER BY seq")
            .map_err(|e| self.db(e))?;
        let rows = st.query_map([id], |r| r.get(0)).map_err(|e| self.db(e))?;
        rows.collect::<Result<Vec<_>, _>>().map_err(|e| self.db(e))
    }

    /// The actions taken on an incident, in the order taken.
    pub fn actions(&self, id: &str) -> Result<Vec<Action>, IncidentError> {
        let mut st = self
            .conn
            .prepare(
                "SELECT action, at_ms, actor, until_ms FROM incident_actions WHERE incident_id = ?1
                 ORDER BY rowid",
            )
            .map_err(|e| self.db(e))?;
        let rows = st
            .query_map([id], |r| action_row(r, 0))
            .map_err(|e| self.db(e))?;
        rows.collect::<Result<Vec<_>, _>>().map_err(|e| self.db(e))
    }

    /// The newest action's number (0 before any): where [`IncidentStore::actions_after`] starts.
    pub fn last_action_number(&self) -> Result<i64, IncidentError> {
        self.conn
            .query_row(
                "SELECT COALESCE(MAX(rowid), 0) FROM incident_actions",
                [],
                |r| r.get(0),
            )
            .map_err(|e| self.db(e))
    }

    /// The actions taken after action number `after`, by whatever connection (the feed, `haulmon
    /// incidents`), oldest first, at most `limit`: (number, incident id, action).
    pub fn actions_after(
        &self,
        after: i64,
        limit: usize,
    ) -> Result<Vec<(i64, String, Action)>, IncidentError> {
        let mut st = self
            .conn
            .prepare(
                "SELECT rowid, incident_id, action, at_ms, actor, until_ms FROM incident_actions
                 WHERE rowid > ?1 ORDER BY rowid LIMIT ?2",
            )
            .map_err(|e| self.db(e))?;
        let rows = st
            .query_map(params![after, limit as i64], |r| {
                Ok((r.get(0)?, r.get(1)?, action_row(r, 2)?))
            })
            .map_err(|e| self.db(e))?;
        rows.collect::<Result<Vec<_>, _>>().map_err(|e| self.db(e))
    }

    /// Someone has seen incident `id` (at `at_ms`; `by` names who, for the audit trail).
    pub fn acknowledge(
        &self,
        id: &str,
        at_ms: i64,
        by: Option<&str>,
    ) -> Result<StoredIncident, IncidentError> {
        self.act(id, at_ms, by, Act::Acknowledge)
    }

    /// Hide incident `id` from the default lists until `until_ms`.
    pub fn snooze(
        &self,
        id: &str,
        at_ms: i64,
        until_ms: i64,
        by: Option<&str>,
    ) -> Result<StoredIncident, IncidentError> {
        self.act(id, at_ms, by, Act::Snooze { until_ms })
    }

    /// One action in one IMMEDIATE transaction (the write lock before the read), as the work orders'
    /// crew actions: of two people acknowledging at once, exactly one succeeds.
    pub fn act(
        &self,
        id: &str,
        at_ms: i64,
        by: Option<&str>,
        action: Act,
    ) -> Result<StoredIncident, IncidentError> {
        let order_rule = |e: OrderError| match e {
            OrderError::BadTime(t) => IncidentError::BadTime(t),
            OrderError::BadActor(why) => IncidentError::BadActor(why),
            e => IncidentError::Orders(e),
        };
        orders::check_time(at_ms).map_err(order_rule)?;
        let by = by
            .map(orders::check_actor)
            .transpose()
            .map_err(order_rule)?;
        if let Act::Snooze { until_ms } = action {
            orders::check_time(until_ms).map_err(order_rule)?;
            if until_ms <= at_ms || until_ms - at_ms > MAX_SNOOZE_MS {
                return Err(IncidentError::BadUntil {
                    id: id.to_string(),
                    at_ms,
                    until_ms,
                });
            }
        }
        let db = |e| self.db(e);
        let tx =
            Transaction::new_unchecked(&self.conn, TransactionBehavior::Immediate).map_err(db)?;
        let i = self.get_unlinked(&tx, id)?;
        if i.state != "open" {
            return Err(IncidentError::Closed {
                id: id.to_string(),
                action: action.name(),
            });
        }
        if let (Act::Acknowledge, Some(ack)) = (action, i.acknowledged_ms) {
            return Err(IncidentError::AlreadyAcknowledged {
                id: id.to_string(),
                at_ms: ack,
                by: i.acknowledged_by,
            });
        }
        let (last_action, last_record): (Option<i64>, i64) = tx
            .query_row(
                "SELECT (SELECT MAX(at_ms) FROM incident_actions WHERE incident_id = ?1),
                        (SELECT MAX(at_ms) FROM incident_records WHERE incident_id = ?1)",
                [id],
                |r| {
                    Ok((
                        r.get(0)?,
                        r.get::<_, Option<i64>>(1)?.unwrap_or(i.opened_ms),
                    ))
                },
            )
            .map_err(db)?;
        let (what, before_ms) = match last_action {
            Some(a) if a > i.opened_ms => ("was last acted on", a),
            _ => ("opened", i.opened_ms),
        };
        if at_ms < before_ms {
            return Err(IncidentError::BeforeTimeline {
                id: id.to_string(),
                action: action.name(),
                at_ms,
                what,
                before_ms,
            });
        }
        let latest = now_ms()
            .max(before_ms)
            .max(last_record)
            .saturating_add(AHEAD_MS);
        if at_ms > latest {
            return Err(IncidentError::TooFarAhead {
                id: id.to_string(),
                action: action.name(),
                at_ms,
                latest_ms: latest,
            });
        }
        let (name, until) = match action {
            Act::Acknowledge => {
                tx.execute(
                    "UPDATE incidents SET acknowledged_ms = ?2, acknowledged_by = ?3 WHERE id = ?1",
                    params![id, at_ms, by],
                )
                .map_err(db)?;
                ("ack", None)
            }
            Act::Snooze { until_ms } => {
                tx.execute(
                    "UPDATE incidents SET snoozed_until_ms = ?2, snoozed_by = ?3 WHERE id = ?1",
                    params![id, until_ms, by],
                )
                .map_err(db)?;
                ("snooze", Some(until_ms))
            }
        };
        tx.execute(
            "INSERT INTO incident_actions (incident_id, action, at_ms, actor, until_ms)
             VALUES (?1, ?2, ?3, ?4, ?5)",
            params![id, name, at_ms, by, until],
        )
        .map_err(db)?;
        let mut i = self.get_unlinked(&tx, id)?;
        tx.commit().map_err(db)?;
        self.link_orders(std::slice::from_mut(&mut i))?;
        Ok(i)
    }

    /// How many incidents the store holds (for messages).
    pub fn count(&self) -> Result<i64, IncidentError> {
        self.conn
            .query_row("SELECT COUNT(*) FROM incidents", [], |r| r.get(0))
            .map_err(|e| self.db(e))
    }
}

enum Fold {
    Known,
    /// Its id and seq are stored with another text: the stored one stays.
    Conflict,
    NewRecord,
    NewIncident,
}

/// One record into the store: kept with the evidence; the incident's row follows it when it is the
/// newest (a raised severity clears the acknowledgement and the snooze).
fn fold_one(tx: &Transaction<'_>, p: &Parsed, text: &str) -> rusqlite::Result<Fold> {
    let l = &p.line;
    let added = tx.execute(
        "INSERT OR IGNORE INTO incident_records (incident_id, seq, change, at_ms, record)
         VALUES (?1, ?2, ?3, ?4, ?5)",
        params![l.id, l.seq, l.change, l.at_ms, text],
    )?;
    if added == 0 {
        let stored: String = tx.query_row(
            "SELECT record FROM incident_records WHERE incident_id = ?1 AND seq = ?2",
            params![l.id, l.seq],
            |r| r.get(0),
        )?;
        return Ok(if stored == text {
            Fold::Known
        } else {
            Fold::Conflict
        });
    }
    let state = if l.change == "closed" {
        "closed"
    } else {
        "open"
    };
    let stored: Option<(u32, String)> = tx
        .query_row(
            "SELECT last_seq, severity FROM incidents WHERE id = ?1",
            [&l.id],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
        .optional()?;
    let fields = params![
        l.id,
        l.cause,
        l.kind,
        l.severity,
        state,
        l.truck,
        l.segment,
        l.route,
        l.index,
        p.opened_ms,
        p.last_ms,
        p.closed_ms,
        l.alerts_total as i64,
        l.reason,
        l.seq,
        text
    ];
    match stored {
        None => {
            tx.execute(
                "INSERT INTO incidents (id, cause, kind, severity, state, truck, segment, route,
                     segment_index, opened_ms, last_ms, closed_ms, alerts_total, reason, last_seq,
                     last_record)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16)",
                fields,
            )?;
            Ok(Fold::NewIncident)
        }
        Some((last_seq, _)) if l.seq < last_seq => Ok(Fold::NewRecord),
        Some((_, severity)) => {
            tx.execute(
                "UPDATE incidents SET cause = ?2, kind = ?3, severity = ?4, state = ?5, truck = ?6,
                     segment = ?7, route = ?8, segment_index = ?9, opened_ms = ?10, last_ms = ?11,
                     closed_ms = ?12, alerts_total = ?13, reason = ?14, last_seq = ?15,
                     last_record = ?16
                 WHERE id = ?1",
                fields,
            )?;
            if rank(&l.severity) > rank(&severity) {
                // Worse than when it was seen: it shows again.
                tx.execute(
                    "UPDATE incidents SET acknowledged_ms = NULL, acknowledged_by = NULL,
                         snoozed_until_ms = NULL, snoozed_by = NULL
                     WHERE id = ?1",
                    [&l.id],
                )?;
            }
            Ok(Fold::NewRecord)
        }
    }
}

/// Fold a whole incidents.jsonl (`log`: its active file; every rotated part of it, in order) into the
/// store in `db`. A log not there yet folds nothing; a last line without its newline (a writer cut
/// short) waits for the next fold.
pub fn fold_log(db: &Path, log: &Path) -> Result<Folded, IncidentError> {
    let rotated = RotatedLog::at(log);
    let read = |source| IncidentError::Read {
        path: log.to_path_buf(),
        source,
    };
    let mut parts: Vec<(PathBuf, Vec<Vec<u8>>)> = Vec::new();
    for part in rotated.parts().map_err(read)? {
        let Some(mut f) = rotated.open_part(part.number, part.active).map_err(read)? else {
            continue;
        };
        let mut bytes = Vec::new();
        std::io::Read::read_to_end(&mut f, &mut bytes).map_err(|source| IncidentError::Read {
            path: part.path.clone(),
            source,
        })?;
        let complete = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
        // Line by line, so that a line that is not UTF-8 is one refused line, not a file refused.
        let mut lines: Vec<Vec<u8>> = bytes[..complete]
            .split(|&b| b == b'\n')
            .map(<[u8]>::to_vec)
            .collect();
        lines.pop(); // after the last newline
        for l in &mut lines {
            if l.last() == Some(&b'\r') {
                l.pop();
            }
        }
        parts.push((part.path, lines));
    }
    let groups: Vec<Lines<'_, Vec<u8>>> = parts
        .iter()
        .map(|(path, lines)| Lines {
            file: Some(path.as_path()),
            first_line: 1,
            lines,
        })
        .collect();
    IncidentStore::open(db)?.fold_lines(&groups)
}

#[cfg(test)]
mod tests {
    use super::*;

    const T0: i64 = 1_561_983_428_184; // 2019-07-01T12:17:08.184Z

    /// A record line of incident `id` as incidents.jsonl has it.
    fn line(id: &str, seq: u32, change: &str, severity: &str, at_ms: i64) -> String {
        let mut v = serde_json::json!({
            "id": id, "seq": seq, "change": change, "at": haulmon_core::time::format_utc_ms(at_ms),
            "at_ms": at_ms, "site": "KUC", "cause": "load", "kind": "overload",
            "severity": severity, "truck": "HT201", "model": "793C",
            "opened": haulmon_core::time::format_utc_ms(T0),
            "start": haulmon_core::time::format_utc_ms(T0 - 60_000),
            "last": haulmon_core::time::format_utc_ms(at_ms), "trucks": ["HT201"], "segments": [],
            "alerts": {}, "alerts_total": seq, "cycles": seq + 1, "findings": 0, "peak": 1.11,
            "reason": format!("record {seq}"), "evidence": {"alerts": [], "more": 0}
        });
        if change == "closed" {
            v["closed"] = haulmon_core::time::format_utc_ms(at_ms).into();
        }
        v.to_string()
    }

    fn store() -> (tempfile::TempDir, IncidentStore) {
        let dir = tempfile::tempdir().unwrap();
        let s = IncidentStore::open(&dir.path().join("orders.sqlite")).unwrap();
        (dir, s)
    }

    fn counts(s: &IncidentStore) -> (i64, i64, i64) {
        let n = |t: &str| -> i64 {
            s.conn
                .query_row(&format!("SELECT COUNT(*) FROM {t}"), [], |r| r.get(0))
                .unwrap()
        };
        (n("incidents"), n("incident_records"), n("incident_actions"))
    }

    /// A record never changes: a line with a stored id and seq but another text is refused (counted,
    /// with its problem, and so never streamed), the stored record stays; the same text again is only
    /// known. Found from outside: a rewrite of seq 18 with another reason was taken, streamed as an
    /// `incident` event, and the API kept the old one, so the stream and the API disagreed.
    #[test]
    fn a_record_rewritten_under_its_id_and_seq_is_refused() {
        let (_dir, mut s) = store();
        let a = "KUC-load-overload-HT201-1";
        let first = line(a, 0, "opened", "warning", T0);
        s.fold(std::slice::from_ref(&first)).unwrap();
        let rewritten = first.replace("record 0", "record 0, rewritten");
        let f = s.fold(&[first.clone(), rewritten]).unwrap();
        assert_eq!(
            (f.known, f.bad, f.refused.clone()),
            (1, 1, vec![1]),
            "{f:?}"
        );
        let problem = &f.bad_lines[0].problem;
        assert!(problem.contains(&format!("{a}#0 differs")), "{problem}");
        assert_eq!(s.get(a).unwrap().reason, "record 0");
    }

    /// Folding the same records again, in another order or from a second writer, changes nothing; the
    /// row follows the newest record (an older one arriving late moves nothing), and a close closes.
    #[test]
    fn folding_is_idempotent_and_follows_the_newest_record() {
        let (_dir, mut s) = store();
        let a = "KUC-load-overload-HT201-1";
        let lines = vec![
            line(a, 0, "opened", "warning", T0),
            line(a, 1, "updated", "warning", T0 + 60_000),
            line("KUC-load-overload-HT301-2", 0, "opened", "critical", T0 + 1),
        ];
        let f = s.fold(&lines).unwrap();
        assert_eq!((f.records, f.incidents, f.known, f.bad), (3, 2, 0, 0));
        let before = (counts(&s), s.get(a).unwrap());
        let again = s.fold(&lines).unwrap();
        assert_eq!((again.records, again.incidents, again.known), (0, 0, 3));
        assert_eq!((counts(&s), s.get(a).unwrap()), before);
        // seq 3 before seq 2: the row is seq 3's, and seq 2 only joins the evidence.
        s.fold(&[line(a, 3, "updated", "warning", T0 + 180_000)])
            .unwrap();
        let f = s
            .fold(&[line(a, 2, "updated", "warning", T0 + 120_000)])
            .unwrap();
        assert_eq!(f.records, 1);
        let i = s.get(a).unwrap();
        assert_eq!(
            (i.seq, i.reason.as_str(), i.last_ms),
            (3, "record 3", T0 + 180_000)
        );
        assert_eq!(s.records(a).unwrap().len(), 4);
        s.fold(&[line(a, 4, "closed", "warning", T0 + 240_000)])
            .unwrap();
        let i = s.get(a).unwrap();
        assert_eq!(
            (i.state.as_str(), i.closed_ms),
            ("closed", Some(T0 + 240_000))
        );
        // Closed incidents are out of the default list, in the closed and the full one.
        let ids =
            |q: Query| -> Vec<String> { s.list(&q).unwrap().0.into_iter().map(|i| i.id).collect() };
        assert_eq!(ids(Query::default()), ["KUC-load-overload-HT301-2"]);
        assert_eq!(
            ids(Query {
                state: StateFilter::Closed,
                ..Query::default()
            }),
            [a]
        );
        assert_eq!(
            ids(Query {
                state: StateFilter::All,
                ..Query::default()
            }),
            ["KUC-load-overload-HT301-2", a],
            "critical first"
        );
        // A damaged line is counted and skipped, the rest folded.
        let f = s
            .fold(&[
                "{\"id\": 1".to_string(),
                line("KUC-load-overload-HT101-3", 0, "opened", "info", T0),
            ])
            .unwrap();
        assert_eq!((f.records, f.bad), (1, 1));
        assert!(f.first_bad.is_some());
    }

    /// Ack and snooze are kept with who and when, in the audit trail; a snooze hides the incident from
    /// the default list until its time, and a record that raises the severity shows it again (both
    /// cleared, the trail kept).
    #[test]
    fn acknowledgements_and_snoozes_are_audited_and_a_raise_shows_again() {
        let (_dir, mut s) = store();
        let a = "KUC-load-overload-HT201-1";
        s.fold(&[line(a, 0, "opened", "warning", T0)]).unwrap();
        let i = s.acknowledge(a, T0 + 1000, Some("  Ana ")).unwrap();
        assert_eq!(
            (i.acknowledged_ms, i.acknowledged_by.as_deref()),
            (Some(T0 + 1000), Some("Ana"))
        );
        let e = s.acknowledge(a, T0 + 2000, Some("Ben")).unwrap_err();
        assert!(
            matches!(e, IncidentError::AlreadyAcknowledged { .. }),
            "{e}"
        );
        assert!(e.to_string().contains("by Ana"), "{e}");
        let now = now_ms();
        let i = s.snooze(a, now, now + 3_600_000, Some("Ana")).unwrap();
        assert!(i.snoozed && i.snoozed_until_ms == Some(now + 3_600_000));
        let listed = |s: &IncidentStore, snoozed: bool| {
            s.list(&Query {
                snoozed,
                ..Query::default()
            })
            .unwrap()
            .0
            .len()
        };
        assert_eq!((listed(&s, false), listed(&s, true)), (0, 1));
        // Same severity: still hidden, still acknowledged.
        s.fold(&[line(a, 1, "updated", "warning", T0 + 60_000)])
            .unwrap();
        assert_eq!(listed(&s, false), 0);
        // Raised: shows again, to be acknowledged again.
        s.fold(&[line(a, 2, "updated", "critical", T0 + 120_000)])
            .unwrap();
        let i = s.get(a).unwrap();
        assert_eq!(
            (i.acknowledged_ms, i.snoozed_until_ms, i.snoozed),
            (None, None, false)
        );
        assert_eq!(listed(&s, false), 1);
        let trail = s.actions(a).unwrap();
        assert_eq!(
            trail
                .iter()
                .map(|t| (t.action.as_str(), t.by.as_deref()))
                .collect::<Vec<_>>(),
            [("ack", Some("Ana")), ("snooze", Some("Ana"))]
        );
        assert_eq!(trail[1].until_ms, Some(now + 3_600_000));
        s.acknowledge(a, now + 1, None).unwrap();
        // A snooze that ran out hides nothing.
        let b = "KUC-load-overload-HT301-2";
        s.fold(&[line(b, 0, "opened", "warning", T0)]).unwrap();
        s.snooze(b, T0 + 1000, T0 + 2000, None).unwrap();
        assert_eq!(listed(&s, false), 2);
        // Closed: nothing more to do.
        s.fold(&[line(b, 1, "closed", "warning", T0 + 5000)])
            .unwrap();
        assert!(matches!(
            s.acknowledge(b, now, None),
            Err(IncidentError::Closed { .. })
        ));
        assert!(matches!(
            s.acknowledge("nope", now, None),
            Err(IncidentError::NotFound(_))
        ));
    }

    /// The work orders' rules for who and when: a `by` with control, invisible or bidi characters, blank
    /// or over 64 characters is refused, as are times outside the calendar, before the opening or the
    /// last action, a day past the clock, and a snooze that ends before it starts or over 30 days
    /// after; nothing is recorded.
    #[test]
    fn bad_names_times_and_snoozes_are_refused() {
        let (_dir, mut s) = store();
        let a = "KUC-load-overload-HT201-1";
        s.fold(&[line(a, 0, "opened", "warning", T0)]).unwrap();
        for by in [
            "",
            "   ",
            "a\nb",
            "\u{1b}[31mred",
            "x\u{202E}y",
            "\u{200B}",
            &"x".repeat(65),
        ] {
            assert!(
                matches!(
                    s.acknowledge(a, T0 + 1, Some(by)),
                    Err(IncidentError::BadActor(_))
                ),
                "{by:?}"
            );
            assert!(matches!(
                s.snooze(a, T0 + 1, T0 + 2, Some(by)),
                Err(IncidentError::BadActor(_))
            ));
        }
        assert!(matches!(
            s.acknowledge(a, -1, None),
            Err(IncidentError::BadTime(-1))
        ));
        let e = s.acknowledge(a, T0 - 1, None).unwrap_err();
        assert!(
            matches!(e, IncidentError::BeforeTimeline { what: "opened", .. }),
            "{e}"
        );
        assert!(e.to_string().contains(a), "{e}");
        assert!(matches!(
            s.acknowledge(a, now_ms() + 2 * AHEAD_MS, None),
            Err(IncidentError::TooFarAhead { .. })
        ));
        for until in [T0 + 10, T0 + 5, T0 + 10 + MAX_SNOOZE_MS + 1] {
            let e = s.snooze(a, T0 + 10, until, None).unwrap_err();
            assert!(matches!(e, IncidentError::BadUntil { .. }), "{until}: {e}");
        }
        assert!(matches!(
            s.snooze(a, T0 + 10, i64::MAX, None),
            Err(IncidentError::BadTime(_))
        ));
        assert_eq!(counts(&s).2, 0, "nothing recorded");
        assert!(s.get(a).unwrap().acknowledged_ms.is_none());
        // 30 days is allowed; then an action before it is refused (the trail stays in order).
        s.snooze(a, T0 + 10, T0 + 10 + MAX_SNOOZE_MS, None).unwrap();
        let e = s.acknowledge(a, T0 + 9, None).unwrap_err();
        assert!(
            matches!(
                e,
                IncidentError::BeforeTimeline {
                    what: "was last acted on",
                    ..
                }
            ),
            "{e}"
        );
        s.acknowledge(a, T0 + 10, Some(&"é".repeat(64))).unwrap();
    }

    /// Views and causes: the grader sees the road, maintenance trucks and sensors, the dispatcher
    /// warnings and above; a road incident links to its segment's active work order.
    #[test]
    fn views_pick_their_causes_and_road_incidents_link_their_order() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("orders.sqlite");
        let mut s = IncidentStore::open(&db).unwrap();
        let rec = |id: &str, cause: &str, severity: &str, segment: Option<u32>| {
            let mut v: serde_json::Value =
                serde_json::from_str(&line(id, 0, "opened", severity, T0)).unwrap();
            v["cause"] = cause.into();
            // A kind of that cause: the store refuses a kind of another.
            v["kind"] = match cause {
                "road" => "rough_segment",
                "truck" => "strut_bias",
                "sensor" => "spike",
                _ => "overload",
            }
            .into();
            if let Some(g) = segment {
                v["segment"] = g.into();
                v["route"] = "ore".into();
                v["index"] = g.into();
                v.as_object_mut().unwrap().remove("truck");
            }
            v.to_string()
        };
        s.fold(&[
            rec("road-3", "road", "warning", Some(3)),
            rec("road-4", "road", "info", Some(4)),
            rec("truck-1", "truck", "critical", None),
            rec("sensor-1", "sensor", "info", None),
            rec("load-1", "load", "warning", None),
        ])
        .unwrap();
        let ids = |view: Option<View>, cause: Option<Cause>| -> Vec<String> {
            let mut v: Vec<String> = s
                .list(&Query {
                    view,
                    cause,
                    ..Query::default()
                })
                .unwrap()
                .0
                .into_iter()
                .map(|i| i.id)
                .collect();
            v.sort();
            v
        };
        assert_eq!(ids(Some(View::Grader), None), ["road-3", "road-4"]);
        assert_eq!(ids(Some(View::Maintenance), None), ["sensor-1", "truck-1"]);
        assert_eq!(
            ids(Some(View::Dispatcher), None),
            ["load-1", "road-3", "truck-1"]
        );
        assert_eq!(ids(Some(View::Dispatcher), Some(Cause::Road)), ["road-3"]);
        assert_eq!(ids(None, Some(Cause::Load)), ["load-1"]);
        let (page, matched) = s
            .list(&Query {
                limit: 2,
                ..Query::default()
            })
            .unwrap();
        assert_eq!((page.len(), matched), (2, 5));
        assert_eq!(page[0].id, "truck-1", "critical first");
        // Segment 3 gets an order: road-3 links to it, road-4 and the others to none.
        assert_eq!(s.get("road-3").unwrap().work_order, None);
        orders::Store::open(&db)
            .unwrap()
            .apply(&[orders::Change::Open {
                segment: 3,
                route: "ore".into(),
                index: 3,
                at_ms: T0,
                priority: 1.2,
                g_n0_m3: None,
            }])
            .unwrap();
        assert_eq!(s.get("road-3").unwrap().work_order, Some(1));
        assert_eq!(s.get("road-4").unwrap().work_order, None);
        assert_eq!(s.get("truck-1").unwrap().work_order, None);
        let listed = s.list(&Query::default()).unwrap().0;
        let road3 = listed.iter().find(|i| i.id == "road-3").unwrap();
        assert_eq!(road3.work_order, Some(1));
    }

    /// The incident tables carry their own version (the file's user_version is the work orders'): a new
    /// file is at the latest, the orders' migration is untouched, and a newer version is refused.
    #[test]
    fn the_incident_schema_is_versioned_beside_the_orders() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("orders.sqlite");
        orders::Store::open(&db).unwrap();
        drop(IncidentStore::open(&db).unwrap());
        orders::Store::open(&db).unwrap();
        let conn = Connection::open(&db).unwrap();
        let v: i64 = conn
            .query_row("SELECT version FROM incident_schema", [], |r| r.get(0))
            .unwrap();
        assert_eq!(v, MIGRATIONS.len() as i64);
        conn.execute("UPDATE incident_schema SET version = 99", [])
            .unwrap();
        assert!(matches!(
            IncidentStore::open(&db),
            Err(IncidentError::UnknownSchema { found: 99, .. })
        ));
    }

    /// Lines out of bounds are refused, counted and named by file, line and problem, never stored: an
    /// id with a bidi override, a control character, a slash, a space at its start or over 256 bytes, a 5 MB reason, a
    /// reason or truck with control or bidi characters, a kind of another cause, a time outside the
    /// calendar, a line that is not UTF-8. Found from outside: each was taken and served. The messages
    /// repeat what the line holds only escaped and cut short.
    #[test]
    fn records_out_of_bounds_are_refused_with_file_line_and_problem() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("orders.sqlite");
        let log = dir.path().join("incidents.jsonl");
        let good = line(
            "KUC-load-overload-HT201-1561983428184",
            0,
            "opened",
            "warning",
            T0,
        );
        let with = |f: &dyn Fn(&mut serde_json::Value)| {
            let mut v: serde_json::Value = serde_json::from_str(&good).unwrap();
            f(&mut v);
            v.to_string()
        };
        let bad: Vec<(String, &str)> = vec![
            (with(&|v| v["id"] = "KUC-load-\u{202E}x-1".into()), "`id`"),
            (with(&|v| v["id"] = "KUC-load-\u{1b}[31m-1".into()), "`id`"),
            (with(&|v| v["id"] = " KUC-load-1".into()), "`id`"),
            (with(&|v| v["id"] = "a/b".into()), "`id`"),
            (with(&|v| v["id"] = "x".repeat(257).into()), "`id`"),
            (with(&|v| v["reason"] = "r".repeat(5 << 20).into()), "bytes"),
            (with(&|v| v["reason"] = "red \u{1b}[31m".into()), "`reason`"),
            (with(&|v| v["reason"] = "a\u{202E}b".into()), "`reason`"),
            (with(&|v| v["truck"] = "HT\u{200B}201".into()), "`truck`"),
            (with(&|v| v["kind"] = "rough_segment".into()), "`kind`"),
            (
                with(&|v| v["opened"] = "0000-01-01T00:00:00Z".into()),
                "`opened`",
            ),
            (with(&|v| v["at_ms"] = (-5).into()), "`at_ms`"),
        ];
        let mut text = String::new();
        for (l, _) in &bad {
            text.push_str(l);
            text.push('\n');
        }
        let mut bytes = text.into_bytes();
        bytes.extend_from_slice(b"{\"id\": \xff}\n");
        bytes.extend_from_slice(format!("{good}\n").as_bytes());
        std::fs::write(&log, bytes).unwrap();
        let f = fold_log(&db, &log).unwrap();
        assert_eq!(
            (f.records, f.incidents, f.bad),
            (1, 1, bad.len() + 1),
            "{f:?}"
        );
        assert_eq!(f.refused, (0..=bad.len()).collect::<Vec<_>>());
        for (i, (b, (_, what))) in f.bad_lines.iter().zip(&bad).enumerate() {
            assert_eq!(
                (b.file.as_deref(), b.line),
                (Some(log.as_path()), i as u64 + 1)
            );
            let message = b.to_string();
            assert!(message.contains(what), "{message}");
            assert!(message.starts_with(&format!("{}: line {}: ", log.display(), i + 1)));
            assert!(message.len() < 400, "{message:.400}");
            assert!(
                !message
                    .chars()
                    .any(|c| c.is_control() || orders::invisible(c)),
                "{message}"
            );
        }
        assert!(f.bad_lines[bad.len()].problem.contains("UTF-8"), "{f:?}");
        let s = IncidentStore::open(&db).unwrap();
        assert_eq!(s.count().unwrap(), 1);
        // The unknown id of a request is echoed escaped and cut short.
        let e = s.get("x\u{202E}\u{1b}[2J").unwrap_err().to_string();
        assert_eq!(e, "no incident \"x\\u{202e}\\u{1b}[2J\"");
        let e = s.get(&"y".repeat(1000)).unwrap_err().to_string();
        assert!(e.len() < 100 && e.ends_with("…\""), "{e}");
        // A snooze refused before the id is looked up names it escaped too.
        let e = s
            .snooze("x\u{202E}", T0, T0 - 1, None)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("incident \"x\\u{202e}\": snooze until"),
            "{e}"
        );
    }

    /// Times in messages keep their milliseconds: an action 84 ms before the opening is not "at
    /// 12:17:08Z before 12:17:08Z".
    #[test]
    fn messages_give_times_to_the_millisecond() {
        let (_dir, mut s) = store();
        let a = "KUC-load-overload-HT201-1";
        s.fold(&[line(a, 0, "opened", "warning", T0)]).unwrap();
        let e = s.acknowledge(a, T0 - 84, None).unwrap_err().to_string();
        assert!(
            e.contains("2019-07-01T12:17:08.100Z") && e.contains("2019-07-01T12:17:08.184Z"),
            "{e}"
        );
    }

    /// A whole log with rotated parts folds once; a last line without its newline waits.
    #[test]
    fn a_log_folds_across_its_parts_and_not_its_torn_end() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("orders.sqlite");
        let log = dir.path().join("incidents.jsonl");
        let a = "KUC-load-overload-HT201-1";
        std::fs::write(
            RotatedLog::at(&log).part_path(1),
            format!("{}\n", line(a, 0, "opened", "warning", T0)),
        )
        .unwrap();
        std::fs::write(
            &log,
            format!(
                "{}\n{}",
                line(a, 1, "updated", "warning", T0 + 1),
                &line(a, 2, "updated", "warning", T0 + 2)[..40]
            ),
        )
        .unwrap();
        let f = fold_log(&db, &log).unwrap();
        assert_eq!((f.records, f.incidents, f.bad), (2, 1, 0));
        assert_eq!(fold_log(&db, &log).unwrap().known, 2);
        assert_eq!(
            fold_log(&db, &dir.path().join("none.jsonl")).unwrap(),
            Folded::default()
        );
    }
}
