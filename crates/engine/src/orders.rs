//! Grading work orders: opened for segments whose roughness is established above the grading level (the
//! segment analyzer's rule, `analyze::segments` "Crossing"), acknowledged and marked done (graded) by the
//! grader crew, then verified on the passes after the grading: closed when the roughness estimate has
//! fallen enough, reopened with the evidence when it has not. Persisted in SQLite (one file,
//! bundled library) with an audit trail of every state change.
//!
//! The decisions (`reconcile`) are a pure function of the stored orders and a replay's segment report; the
//! `Store` only reads and writes them, so the lifecycle is tested without a database and the database
//! without the lifecycle.

use rusqlite::{params, Connection, OptionalExtension, Transaction, TransactionBehavior};
use serde::Serialize;

use crate::analyze::segments::{Crossing, SegmentReport};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum State {
    Open,
    Acknowledged,
    /// Graded by the crew; waiting for passes to verify.
    Done,
    /// Verified: the grading worked.
    Closed,
}

impl State {
    pub fn as_str(self) -> &'static str {
        match self {
            State::Open => "open",
            State::Acknowledged => "acknowledged",
            State::Done => "done",
            State::Closed => "closed",
        }
    }

    pub fn parse(s: &str) -> Option<State> {
        Some(match s {
            "open" => State::Open,
            "acknowledged" => State::Acknowledged,
            "done" => State::Done,
            "closed" => State::Closed,
            _ => return None,
        })
    }

    /// Open, acknowledged and done orders are active: a segment has at most one.
    pub fn active(self) -> bool {
        self != State::Closed
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct WorkOrder {
    pub id: i64,
    pub segment: usize,
    pub route: String,
    pub index: usize,
    pub state: State,
    /// Log time of the evidence that opened it (the end of the pass at which the opening rule held),
    /// Unix ms.
    pub opened_ms: i64,
    pub priority: f64,
    /// Roughness estimate when opened (or last reopened), m³.
    pub g_n0_at_open_m3: Option<f64>,
    pub acknowledged_ms: Option<i64>,
    pub graded_ms: Option<i64>,
    pub closed_ms: Option<i64>,
    pub reopen_count: u32,
    /// The last verification: G(n0) after grading and the passes it rests on, as text.
    pub evidence: Option<String>,
}

/// How to verify (when to open is the segment analyzer's rule: a report's `work_order.due_ms`, a
/// crossing).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Policy {
    /// Passes after the grading needed before judging it.
    pub verify_passes: u64,
    /// The grading worked if G(n0) after it is at most this share of G(n0) at opening.
    pub verify_fraction: f64,
}

impl Default for Policy {
    fn default() -> Self {
        Policy {
            verify_passes: 20,
            verify_fraction: 0.5,
        }
    }
}

impl Policy {
    pub fn from_config(c: &haulmon_core::config::Config) -> Policy {
        Policy {
            verify_passes: c.segments.verify_passes,
            verify_fraction: c.segments.verify_fraction,
        }
    }
}

fn utc(ms: i64) -> String {
    jiff::Timestamp::from_millisecond(ms).map_or_else(|_| ms.to_string(), |t| format!("{t:.0}"))
}

/// A time in a message, to the millisecond: a crew action refused for being 84 ms early must not read
/// as dated the same second as what it was before (found from outside on the incidents' messages).
fn utc_ms(ms: i64) -> String {
    haulmon_core::time::format_utc_ms(ms)
}

/// Orders as a short table (times UTC).
pub fn table(orders: &[WorkOrder]) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:>4} {:<13} {:>7} {:<8} {:>5} {:<20} {:>8} {:>11} {:>7}  evidence",
        "id",
        "state",
        "segment",
        "route",
        "index",
        "opened (UTC)",
        "priority",
        "G(n0) 1e-6",
        "reopen"
    );
    for o in orders {
        let _ = writeln!(
            s,
            "{:>4} {:<13} {:>7} {:<8} {:>5} {:<20} {:>8.2} {:>11} {:>7}  {}",
            o.id,
            o.state.as_str(),
            o.segment,
            o.route,
            o.index,
            utc(o.opened_ms),
            o.priority,
            o.g_n0_at_open_m3
                .map_or("-".into(), |g| format!("{:.0}", g * 1e6)),
            o.reopen_count,
            o.evidence.as_deref().unwrap_or("")
        );
    }
    s
}

/// One line per change, for the replay's output.
pub fn describe(changes: &[Change]) -> String {
    let mut s = String::new();
    for c in changes {
        let line = match c {
            Change::Open {
                segment,
                route,
                index,
                priority,
                ..
            } => {
                format!(
                    "opened: segment {segment} ({route} #{index}), grading priority {priority:.2}"
                )
            }
            Change::Close { id, evidence, .. } => {
                format!("closed {id}: grading verified: {evidence}")
            }
            Change::Reopen { id, evidence, .. } => {
                format!("reopened {id}: grading not verified: {evidence}")
            }
        };
        s.push_str(&line);
        s.push('\n');
    }
    s
}

/// A change `reconcile` decided.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Change {
    Open {
        segment: usize,
        route: String,
        index: usize,
        at_ms: i64,
        priority: f64,
        g_n0_m3: Option<f64>,
    },
    Close {
        id: i64,
        at_ms: i64,
        evidence: String,
    },
    Reopen {
        id: i64,
        at_ms: i64,
        evidence: String,
        g_n0_m3: Option<f64>,
    },
}

/// Roughness after a time: pass-weighted mean of the windows that start at or after it, and their passes.
fn after(report: &SegmentReport, t_ms: i64) -> (Option<f64>, u64) {
    let (mut sum, mut w, mut passes) = (0.0, 0.0, 0u64);
    for win in report.windows.iter().filter(|w| w.window_start_ms >= t_ms) {
        passes += win.passes;
        if let Some(g) = win.g_n0_est_m3 {
            sum += g * win.passes as f64;
            w += win.passes as f64;
        }
    }
    ((w > 0.0).then(|| sum / w), passes)
}

/// Decide what a segment report means for the orders: open orders for segments where the report says one
/// is due (`work_order.due_ms`: the opening rule held and the segment was not re-armed since) and that
/// have no active order, at the time it became due, unless a grading verified since came after it (the
/// evidence is older than the road); verify done orders whose segment has enough passes after the
/// grading (close if the roughness fell to `verify_fraction` of its value at opening, else reopen).
pub fn reconcile(orders: &[WorkOrder], report: &[SegmentReport], policy: &Policy) -> Vec<Change> {
    let mut changes = Vec::new();
    for r in report {
        let active = orders
            .iter()
            .find(|o| o.segment == r.def.segment && o.state.active());
        match active {
            None => {
                let Some(due) = r.work_order.as_ref().and_then(|w| w.due_ms) else {
                    continue;
                };
                let graded = orders
                    .iter()
                    .filter(|o| o.segment == r.def.segment && o.state == State::Closed)
                    .filter_map(|o| o.graded_ms)
                    .max();
                if graded.is_none_or(|g| due > g) {
                    changes.push(Change::Open {
                        segment: r.def.segment,
                        route: r.def.route.clone(),
                        index: r.def.index,
                        at_ms: due,
                        priority: r.grading_priority,
                        g_n0_m3: r.g_n0_est_m3,
                    });
                }
            }
            Some(o) if o.state == State::Done => {
                let graded = o.graded_ms.unwrap_or(i64::MAX);
                let (g_after, passes) = after(r, graded);
                if passes < policy.verify_passes {
                    continue;
                }
                let (Some(g_after), Some(g_before)) = (g_after, o.g_n0_at_open_m3) else {
                    continue;
                };
                let at = r.last_ms.unwrap_or(graded);
                let evidence = format!(
                    "G(n0) {:.0}e-6 m³ over {passes} passes after grading, {:.0}e-6 at opening (ratio {:.2}, pass at <= {:.2})",
                    g_after * 1e6,
                    g_before * 1e6,
                    g_after / g_before,
                    policy.verify_fraction
                );
                if g_after <= policy.verify_fraction * g_before {
                    changes.push(Change::Close {
                        id: o.id,
                        at_ms: at,
                        evidence,
                    });
                } else {
                    changes.push(Change::Reopen {
                        id: o.id,
                        at_ms: at,
                        evidence,
                        g_n0_m3: Some(g_after),
                    });
                }
            }
            Some(_) => {}
        }
    }
    changes
}

#[derive(Debug, thiserror::Error)]
pub enum OrderError {
    #[error("work-order database {path}: {source}")]
    Db {
        path: String,
        source: rusqlite::Error,
    },
    #[error("no work order {0}")]
    NotFound(i64),
    #[error("work order {id} is {state}; {action} needs {needs}")]
    BadTransition {
        id: i64,
        state: &'static str,
        action: &'static str,
        needs: &'static str,
    },
    #[error("time {0} ms is not a time between 1970 and 9999 (milliseconds since 1970-01-01 UTC)")]
    BadTime(i64),
    /// A crew action dated before the order's last step (it opened, or was acknowledged).
    #[error(
        "work order {id}: {action} at {} is before the order {what} at {}",
        utc_ms(*at_ms),
        utc_ms(*before_ms)
    )]
    BeforeTimeline {
        id: i64,
        action: &'static str,
        at_ms: i64,
        what: &'static str,
        before_ms: i64,
    },
    /// A crew action dated more than a day past both the clock and the order's last step.
    #[error(
        "work order {id}: {action} at {} is more than a day ahead of the clock and of the order's \
         last step (latest {})",
        utc_ms(*at_ms),
        utc_ms(*latest_ms)
    )]
    TooFarAhead {
        id: i64,
        action: &'static str,
        at_ms: i64,
        latest_ms: i64,
    },
    #[error("`by` {0}")]
    BadActor(&'static str),
    #[error(
        "work-order database {path} has schema version {found}; this haulmon knows up to {known}"
    )]
    UnknownSchema {
        path: String,
        found: i64,
        known: i64,
    },
}

/// The latest time an order may carry: 9999-12-31T23:59:59.999Z.
const LAST_MS: i64 = 253_402_300_799_999;

pub fn check_time(at_ms: i64) -> Result<(), OrderError> {
    if (0..=LAST_MS).contains(&at_ms) {
        Ok(())
    } else {
        Err(OrderError::BadTime(at_ms))
    }
}

/// The most characters a `by` name may have (after trimming).
pub const MAX_ACTOR_CHARS: usize = 64;

/// The name of who acted (`by`), as kept in the audit trail: trimmed, 1 to [`MAX_ACTOR_CHARS`]
/// characters, and no control character anywhere (ESC, CR, LF, NUL and the rest of `char::is_control`),
/// so that `orders history` prints one line per event and nothing a terminal would act on.
pub fn check_actor(by: &str) -> Result<&str, OrderError> {
    if by.chars().any(char::is_control) {
        return Err(OrderError::BadActor(
            "must not hold control characters (newlines, escapes, NUL)",
        ));
    }
    if by.chars().any(invisible) {
        return Err(OrderError::BadActor(
            "must not hold invisible or direction-changing characters (zero-width spaces, bidi \
             overrides, line separators)",
        ));
    }
    let name = by.trim();
    if name.is_empty() || name.chars().count() > MAX_ACTOR_CHARS {
        return Err(OrderError::BadActor("must be a name of 1 to 64 characters"));
    }
    Ok(name)
}

pub use haulmon_core::text::invisible;

/// How far past the later of the wall clock and the order's last step a crew action may be dated: a
/// tablet's clock can run ahead, but an action dated in 9999 would lock the order (found from outside:
/// an ack at 9999-12-31 made every later `done` "before the acknowledgement").
const AHEAD_MS: i64 = 86_400_000;

/// The SQLite store.
pub struct Store {
    conn: Connection,
    path: String,
}

/// The schema, as ordered migrations: entry `i` takes a database from `PRAGMA user_version` i to i + 1.
/// Version 1 is the first schema (a database from before versions were kept holds the same tables, and
/// `IF NOT EXISTS` makes the step a no-op there). Append a step for each change; never edit one. Every
/// step is a no-op where its change is already there, so a file whose version was lost or reset is
/// brought up to date too.
enum Step {
    Sql(&'static str),
    /// `ALTER TABLE table ADD COLUMN column decl`, unless the column exists.
    AddColumn {
        table: &'static str,
        column: &'static str,
        decl: &'static str,
    },
}

const MIGRATIONS: &[Step] = &[
    Step::Sql(
        "
CREATE TABLE IF NOT EXISTS work_orders (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    segment INTEGER NOT NULL,
    route TEXT NOT NULL,
    segment_index INTEGER NOT NULL,
    state TEXT NOT NULL,
    opened_ms INTEGER NOT NULL,
    priority REAL NOT NULL,
    g_n0_at_open_m3 REAL,
    acknowledged_ms INTEGER,
    graded_ms INTEGER,
    closed_ms INTEGER,
    reopen_count INTEGER NOT NULL DEFAULT 0,
    evidence TEXT
);
CREATE TABLE IF NOT EXISTS order_events (
    order_id INTEGER NOT NULL REFERENCES work_orders(id),
    at_ms INTEGER NOT NULL,
    state TEXT NOT NULL,
    note TEXT
);
",
    ),
    // Who acted: the name a crew member gave on the dashboard or with `orders ack|done --by`.
    Step::AddColumn {
        table: "order_events",
        column: "actor",
        decl: "TEXT",
    },
];

impl Step {
    fn run(&self, tx: &Connection) -> rusqlite::Result<()> {
        match self {
            Step::Sql(sql) => tx.execute_batch(sql),
            Step::AddColumn {
                table,
                column,
                decl,
            } => {
                let exists: bool = tx.query_row(
                    &format!(
                        "SELECT COUNT(*) > 0 FROM pragma_table_info('{table}') WHERE name = ?1"
                    ),
                    [column],
                    |r| r.get(0),
                )?;
                if !exists {
                    tx.execute_batch(&format!("ALTER TABLE {table} ADD COLUMN {column} {decl}"))?;
                }
                Ok(())
            }
        }
    }
}

/// Bring the database to the latest schema, each step in one IMMEDIATE transaction with its version bump.
/// The version is read again inside each transaction, so two processes opening a new file at once do not
/// both run a step.
fn migrate(conn: &mut Connection, path: &str) -> Result<(), OrderError> {
    let db = |source| OrderError::Db {
        path: path.to_string(),
        source,
    };
    let known = MIGRATIONS.len() as i64;
    let version = |c: &Connection| c.query_row("PRAGMA user_version", [], |r| r.get::<_, i64>(0));
    // Up to date (every open but the first): no write lock taken.
    if version(conn).map_err(db)? == known {
        return Ok(());
    }
    loop {
        let tx = conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(db)?;
        let found = version(&tx).map_err(db)?;
        // Newer than this binary, or not a version haulmon ever wrote (negative).
        if !(0..=known).contains(&found) {
            return Err(OrderError::UnknownSchema {
                path: path.to_string(),
                found,
                known,
            });
        }
        if found == known {
            return Ok(());
        }
        MIGRATIONS[found as usize].run(&tx).map_err(db)?;
        tx.pragma_update(None, "user_version", found + 1)
            .map_err(db)?;
        tx.commit().map_err(db)?;
    }
}

/// A crew's state change: the states it starts from, the update (`?1` the id, `?2` the time) and the
/// audit event it leaves.
struct CrewAction {
    name: &'static str,
    from: &'static [State],
    needs: &'static str,
    update: &'static str,
    to: State,
    note: &'static str,
}

const ACKNOWLEDGE: CrewAction = CrewAction {
    name: "acknowledge",
    from: &[State::Open],
    needs: "open",
    update: "UPDATE work_orders SET state = 'acknowledged', acknowledged_ms = ?2 WHERE id = ?1",
    to: State::Acknowledged,
    note: "",
};

const DONE: CrewAction = CrewAction {
    name: "done",
    from: &[State::Open, State::Acknowledged],
    needs: "open or acknowledged",
    update: "UPDATE work_orders SET state = 'done', graded_ms = ?2 WHERE id = ?1",
    to: State::Done,
    note: "graded",
};

const SELECT_ORDER: &str =
    "SELECT id, segment, route, segment_index, state, opened_ms, priority, g_n0_at_open_m3,
            acknowledged_ms, graded_ms, closed_ms, reopen_count, evidence
     FROM work_orders";

fn order_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<WorkOrder> {
    let state: String = r.get(4)?;
    Ok(WorkOrder {
        id: r.get(0)?,
        segment: r.get::<_, i64>(1)? as usize,
        route: r.get(2)?,
        index: r.get::<_, i64>(3)? as usize,
        state: State::parse(&state).unwrap_or(State::Open),
        opened_ms: r.get(5)?,
        priority: r.get(6)?,
        g_n0_at_open_m3: r.get(7)?,
        acknowledged_ms: r.get(8)?,
        graded_ms: r.get(9)?,
        closed_ms: r.get(10)?,
        reopen_count: r.get::<_, i64>(11)? as u32,
        evidence: r.get(12)?,
    })
}

fn get_order(conn: &Connection, id: i64) -> rusqlite::Result<Option<WorkOrder>> {
    conn.query_row(&format!("{SELECT_ORDER} WHERE id = ?1"), [id], order_row)
        .optional()
}

/// Orders for segments where an order became due (crossings) and that have no active order, opened at
/// the crossing's time (the end of the pass at which the rule held).
pub fn open_for(orders: &[WorkOrder], crossings: &[Crossing]) -> Vec<Change> {
    let mut opened: Vec<usize> = Vec::new();
    let mut changes = Vec::new();
    for c in crossings {
        let active = orders
            .iter()
            .any(|o| o.segment == c.segment && o.state.active());
        if active || opened.contains(&c.segment) {
            continue;
        }
        opened.push(c.segment);
        changes.push(Change::Open {
            segment: c.segment,
            route: c.route.clone(),
            index: c.index,
            at_ms: c.at_ms,
            priority: c.priority,
            g_n0_m3: c.g_n0_m3,
        });
    }
    changes
}

/// Open orders for `crossings` in `db` at once (the daemon, after each batch); returns the changes.
pub fn open_crossed(
    db: &std::path::Path,
    crossings: &[Crossing],
) -> Result<Vec<Change>, OrderError> {
    if crossings.is_empty() {
        return Ok(Vec::new());
    }
    let mut store = Store::open(db)?;
    let changes = open_for(&store.all()?, crossings);
    store.apply(&changes)?;
    Ok(changes)
}

/// The estimate an order waiting for its grading is judged against, as the latest report has it:
/// (id, priority, G(n0)) for each open or acknowledged order whose segment is in the report. A first
/// order takes the segment's whole history; a reopened one the windows since it reopened (its failed
/// grading's result until those have passes).
pub fn refresh(orders: &[WorkOrder], report: &[SegmentReport]) -> Vec<(i64, f64, Option<f64>)> {
    orders
        .iter()
        .filter(|o| matches!(o.state, State::Open | State::Acknowledged))
        .filter_map(|o| {
            let r = report.iter().find(|r| r.def.segment == o.segment)?;
            let g = if o.reopen_count == 0 {
                r.g_n0_est_m3
            } else {
                after(r, o.opened_ms).0.or(o.g_n0_at_open_m3)
            };
            let changed = o.priority != r.grading_priority || o.g_n0_at_open_m3 != g;
            changed.then_some((o.id, r.grading_priority, g))
        })
        .collect()
}

/// Bring the orders stored in `db` up to date (what `replay --orders` and the daemon's reports do):
/// orders for `crossings` first, in sample order, then the reconciliation with the segment report, then
/// the waiting orders' estimates refreshed. Returns the state changes.
pub fn update(
    db: &std::path::Path,
    crossings: &[Crossing],
    report: &[SegmentReport],
    config: &haulmon_core::config::Config,
) -> Result<Vec<Change>, OrderError> {
    let mut store = Store::open(db)?;
    let mut changes = open_for(&store.all()?, crossings);
    store.apply(&changes)?;
    let reconciled = reconcile(&store.all()?, report, &Policy::from_config(config));
    store.apply(&reconciled)?;
    changes.extend(reconciled);
    store.refresh(&refresh(&store.all()?, report))?;
    Ok(changes)
}

impl Store {
    pub fn open(path: &std::path::Path) -> Result<Store, OrderError> {
        let p = path.display().to_string();
        let db = |source| OrderError::Db {
            path: p.clone(),
            source,
        };
        let mut conn = Connection::open(path).map_err(db)?;
        // WAL: a reader (the dashboard, a CLI) never blocks the writer; each change is one transaction,
        // so a crash loses nothing that was committed.
        conn.pragma_update(None, "journal_mode", "WAL")
            .map_err(db)?;
        // Two writers share the file (the live daemon reconciles while `haulmon serve` or the CLI records
        // an acknowledgement): a writer waits for the other's short transaction instead of failing.
        conn.busy_timeout(std::time::Duration::from_secs(10))
            .map_err(db)?;
        migrate(&mut conn, &p)?;
        Ok(Store { conn, path: p })
    }

    fn db(&self, source: rusqlite::Error) -> OrderError {
        OrderError::Db {
            path: self.path.clone(),
            source,
        }
    }

    pub fn all(&self) -> Result<Vec<WorkOrder>, OrderError> {
        let mut st = self
            .conn
            .prepare(&format!("{SELECT_ORDER} ORDER BY id"))
            .map_err(|e| self.db(e))?;
        let rows = st.query_map([], order_row).map_err(|e| self.db(e))?;
        rows.collect::<Result<Vec<_>, _>>().map_err(|e| self.db(e))
    }

    pub fn get(&self, id: i64) -> Result<WorkOrder, OrderError> {
        get_order(&self.conn, id)
            .map_err(|e| self.db(e))?
            .ok_or(OrderError::NotFound(id))
    }

    /// One crew action in a single IMMEDIATE transaction (the write lock taken before the read): check
    /// that the order is in one of the action's states and that `at_ms` is not before its opening (nor,
    /// for done, before its acknowledgement), move it on, and log the event. Two crews acting on one
    /// order at once: exactly one succeeds, the other is told the order's new state.
    fn transition(
        &self,
        id: i64,
        at_ms: i64,
        a: &CrewAction,
        by: Option<&str>,
    ) -> Result<WorkOrder, OrderError> {
        check_time(at_ms)?;
        let by = by.map(check_actor).transpose()?;
        let db = |e| self.db(e);
        let tx =
            Transaction::new_unchecked(&self.conn, TransactionBehavior::Immediate).map_err(db)?;
        let o = get_order(&tx, id)
            .map_err(db)?
            .ok_or(OrderError::NotFound(id))?;
        if !a.from.contains(&o.state) {
            return Err(OrderError::BadTransition {
                id,
                state: o.state.as_str(),
                action: a.name,
                needs: a.needs,
            });
        }
        let (what, before_ms) = match o.acknowledged_ms {
            Some(ack) if ack > o.opened_ms => ("was acknowledged", ack),
            _ => ("opened", o.opened_ms),
        };
        if at_ms < before_ms {
            return Err(OrderError::BeforeTimeline {
                id,
                action: a.name,
                at_ms,
                what,
                before_ms,
            });
        }
        let now_ms = jiff::Timestamp::now().as_millisecond();
        let latest = now_ms.max(before_ms).saturating_add(AHEAD_MS);
        if at_ms > latest {
            return Err(OrderError::TooFarAhead {
                id,
                action: a.name,
                at_ms,
                latest_ms: latest,
            });
        }
        tx.execute(a.update, params![id, at_ms]).map_err(db)?;
        tx.execute(
            "INSERT INTO order_events (order_id, at_ms, state, note, actor) VALUES (?1, ?2, ?3, ?4, ?5)",
            params![id, at_ms, a.to.as_str(), a.note, by],
        )
        .map_err(db)?;
        let o = get_order(&tx, id)
            .map_err(db)?
            .ok_or(OrderError::NotFound(id))?;
        tx.commit().map_err(db)?;
        Ok(o)
    }

    /// Store refreshed estimates of waiting orders (no state change, so no audit event).
    pub fn refresh(&mut self, refreshed: &[(i64, f64, Option<f64>)]) -> Result<(), OrderError> {
        if refreshed.is_empty() {
            return Ok(());
        }
        let path = self.path.clone();
        let db = |source| OrderError::Db {
            path: path.clone(),
            source,
        };
        let tx = self.conn.transaction().map_err(db)?;
        for (id, priority, g) in refreshed {
            // A crew action may have moved the order on since it was read: only a waiting order changes.
            tx.execute(
                "UPDATE work_orders SET priority = ?2, g_n0_at_open_m3 = ?3
                 WHERE id = ?1 AND state IN ('open', 'acknowledged')",
                params![id, priority, g],
            )
            .map_err(db)?;
        }
        tx.commit().map_err(db)
    }

    /// Apply `reconcile`'s changes, each in its own transaction. Returns the ids touched.
    pub fn apply(&mut self, changes: &[Change]) -> Result<Vec<i64>, OrderError> {
        let mut ids = Vec::new();
        let path = self.path.clone();
        let db = |source| OrderError::Db {
            path: path.clone(),
            source,
        };
        for c in changes {
            let tx = self.conn.transaction().map_err(db)?;
            let id = match c {
                Change::Open {
                    segment,
                    route,
                    index,
                    at_ms,
                    priority,
                    g_n0_m3,
                } => {
                    tx.execute(
                        "INSERT INTO work_orders (segment, route, segment_index, state, opened_ms, priority, g_n0_at_open_m3)
                         VALUES (?1, ?2, ?3, 'open', ?4, ?5, ?6)",
                        params![*segment as i64, route, *index as i64, at_ms, priority, g_n0_m3],
                    )
                    .map_err(db)?;
                    let id = tx.last_insert_rowid();
                    tx.execute(
                        "INSERT INTO order_events (order_id, at_ms, state, note) VALUES (?1, ?2, 'open', ?3)",
                        params![id, at_ms, format!("grading priority {priority:.2}")],
                    )
                    .map_err(db)?;
                    id
                }
                Change::Close {
                    id,
                    at_ms,
                    evidence,
                } => {
                    tx.execute(
                        "UPDATE work_orders SET state = 'closed', closed_ms = ?2, evidence = ?3 WHERE id = ?1",
                        params![id, at_ms, evidence],
                    )
                    .map_err(db)?;
                    tx.execute(
                        "INSERT INTO order_events (order_id, at_ms, state, note) VALUES (?1, ?2, 'closed', ?3)",
                        params![id, at_ms, evidence],
                    )
                    .map_err(db)?;
                    *id
                }
                Change::Reopen {
                    id,
                    at_ms,
                    evidence,
                    g_n0_m3,
                } => {
                    tx.execute(
                        "UPDATE work_orders SET state = 'open', evidence = ?3, reopen_count = reopen_count + 1,
                                acknowledged_ms = NULL, graded_ms = NULL, g_n0_at_open_m3 = ?4, opened_ms = ?2
                         WHERE id = ?1",
                        params![id, at_ms, evidence, g_n0_m3],
                    )
                    .map_err(db)?;
                    tx.execute(
                        "INSERT INTO order_events (order_id, at_ms, state, note) VALUES (?1, ?2, 'open', ?3)",
                        params![id, at_ms, format!("reopened: {evidence}")],
                    )
                    .map_err(db)?;
                    *id
                }
            };
            tx.commit().map_err(db)?;
            ids.push(id);
        }
        Ok(ids)
    }

    /// The crew has seen the order; `by` names who, for the audit trail.
    pub fn acknowledge(
        &self,
        id: i64,
        at_ms: i64,
        by: Option<&str>,
    ) -> Result<WorkOrder, OrderError> {
        self.transition(id, at_ms, &ACKNOWLEDGE, by)
    }

    /// The segment was graded at `graded_ms` (log time); the next passes verify it.
    pub fn done(&self, id: i64, graded_ms: i64, by: Option<&str>) -> Result<WorkOrder, OrderError> {
        self.transition(id, graded_ms, &DONE, by)
    }

    /// SQLite's `data_version`: changes whenever another connection commits to the file, so that a
    /// watcher learns of a change without reading the tables.
    pub fn data_version(&self) -> Result<i64, OrderError> {
        self.conn
            .query_row("PRAGMA data_version", [], |r| r.get(0))
            .map_err(|e| self.db(e))
    }

    /// The audit trail of one order: (time, state, note and who acted).
    pub fn history(&self, id: i64) -> Result<Vec<(i64, String, String)>, OrderError> {
        let mut st = self
            .conn
            .prepare("SELECT at_ms, state, ltrim(COALESCE(note, '') || COALESCE(' by ' || actor, '')) FROM order_events WHERE order_id = ?1 ORDER BY rowid")
            .map_err(|e| self.db(e))?;
        let rows = st
            .query_map([id], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
            .map_err(|e| self.db(e))?;
        rows.collect::<Result<Vec<_>, _>>().map_err(|e| self.db(e))
    }

    /// Whether the file holds any order (for messages).
    pub fn count(&self) -> Result<i64, OrderError> {
        self.conn
            .query_row("SELECT COUNT(*) FROM work_orders", [], |r| r.get(0))
            .optional()
            .map(|v| v.unwrap_or(0))
            .map_err(|e| self.db(e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analyze::segments::{
        SegmentDef, SegmentReport, SegmentWindowReport, WorkOrderEstimate,
    };

    const DAY: i64 = 86_400_000;

    /// A segment's report whose windows are `(start, passes, G)`; a priority of 1 or more stands for the
    /// opening rule holding at its last sample.
    fn report(segment: usize, priority: f64, windows: &[(i64, u64, f64)]) -> SegmentReport {
        let last_ms = windows.last().map(|w| w.0 + DAY - 1);
        SegmentReport {
            def: SegmentDef {
                segment,
                route: "ore".into(),
                section: "seed".into(),
                index: segment,
                start: [0.0, 0.0],
                end: [50.0, 0.0],
                length_m: 50.0,
                road: None,
                retired: false,
            },
            first_ms: windows.first().map(|w| w.0),
            last_ms,
            samples: 0,
            passes: windows.iter().map(|w| w.1).sum(),
            trucks: 1,
            tonnage_t: 0.0,
            mean_speed_kmh: None,
            dfc_loaded_mean: None,
            dfc_loaded_max: None,
            rough_road_events: 0,
            torsion_events: 0,
            g_n0_est_m3: windows.last().map(|w| w.2),
            g_n0_se_m3: None,
            iso_class: None,
            grading_priority: priority,
            work_order: windows.last().map(|w| WorkOrderEstimate {
                passes: w.1,
                g_n0_m3: w.2,
                g_n0_lower_m3: None,
                g_n0_upper_m3: None,
                due_ms: last_ms.filter(|_| priority >= 1.0),
            }),
            structure: None,
            windows: windows
                .iter()
                .map(|&(t, passes, g)| SegmentWindowReport {
                    window_start_ms: t,
                    passes,
                    g_n0_est_m3: Some(g),
                    iso_class: None,
                    damage: None,
                })
                .collect(),
        }
    }

    /// The whole lifecycle through the store: open, acknowledge, done, a grading that did not work
    /// (reopen with evidence), done again, a grading that worked (close); and it all survives closing and
    /// reopening the database file.
    #[test]
    fn lifecycle_with_reopen_persists_across_a_restart() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("orders.sqlite");
        let policy = Policy::default();
        let day1 = [(0, 40, 4000e-6)];
        {
            let mut store = Store::open(&path).unwrap();
            // A rough segment opens an order; a smooth one does not.
            let changes = reconcile(
                &[],
                &[report(3, 2.0, &day1), report(4, 0.3, &day1)],
                &policy,
            );
            assert_eq!(changes.len(), 1);
            store.apply(&changes).unwrap();
            // A second run on the same evidence opens nothing new.
            let again = reconcile(&store.all().unwrap(), &[report(3, 2.0, &day1)], &policy);
            assert!(again.is_empty(), "{again:?}");
            let o = store.acknowledge(1, DAY, None).unwrap();
            assert_eq!(o.state, State::Acknowledged);
            assert!(store.acknowledge(1, DAY, None).is_err());
            store.done(1, DAY, None).unwrap();
        }
        // Restart: the state is on disk.
        let mut store = Store::open(&path).unwrap();
        let o = store.get(1).unwrap();
        assert_eq!((o.state, o.graded_ms), (State::Done, Some(DAY)));
        // Too few passes after the grading: wait.
        let few = [(0, 40, 4000e-6), (DAY, 5, 3900e-6)];
        assert!(reconcile(&store.all().unwrap(), &[report(3, 2.0, &few)], &policy).is_empty());
        // Still rough after enough passes: reopen, with the evidence.
        let rough = [(0, 40, 4000e-6), (DAY, 30, 3500e-6)];
        let c = reconcile(&store.all().unwrap(), &[report(3, 1.7, &rough)], &policy);
        assert!(matches!(c[..], [Change::Reopen { id: 1, .. }]), "{c:?}");
        store.apply(&c).unwrap();
        let o = store.get(1).unwrap();
        assert_eq!((o.state, o.reopen_count), (State::Open, 1));
        assert!(
            o.evidence.as_deref().unwrap().contains("ratio 0.88"),
            "{:?}",
            o.evidence
        );
        // Graded again on day 2; day 3 is smooth: close.
        store.done(1, 2 * DAY, None).unwrap();
        let smooth = [(0, 40, 4000e-6), (DAY, 30, 3500e-6), (2 * DAY, 25, 600e-6)];
        let c = reconcile(&store.all().unwrap(), &[report(3, 0.3, &smooth)], &policy);
        assert!(matches!(c[..], [Change::Close { id: 1, .. }]), "{c:?}");
        store.apply(&c).unwrap();
        assert_eq!(store.get(1).unwrap().state, State::Closed);
        assert!(store.done(1, 3 * DAY, None).is_err());
        let states: Vec<String> = store.history(1).unwrap().into_iter().map(|h| h.1).collect();
        assert_eq!(
            states,
            ["open", "acknowledged", "done", "open", "done", "closed"]
        );
        // A closed order leaves the segment free for a new one when it gets rough again.
        let c = reconcile(&store.all().unwrap(), &[report(3, 1.5, &smooth)], &policy);
        assert!(matches!(c[..], [Change::Open { segment: 3, .. }]));
        drop(store);
        let store = Store::open(&path).unwrap();
        assert_eq!(store.count().unwrap(), 1);
    }

    /// A file as 8111aae wrote it (the first schema, no version) gains the audit's `actor` column.
    #[test]
    fn a_file_of_the_first_schema_gains_the_actor_column() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("orders.sqlite");
        MIGRATIONS[0]
            .run(&Connection::open(&path).unwrap())
            .unwrap();
        one_open_order(&path);
        let store = Store::open(&path).unwrap();
        store.acknowledge(1, DAY, Some("Ann")).unwrap();
        let history = store.history(1).unwrap();
        assert_eq!(history[1].1, "acknowledged");
        assert_eq!(history[1].2, "by Ann");
    }

    fn crossing(segment: usize, at_ms: i64, g: f64) -> Crossing {
        Crossing {
            segment,
            route: "ore".into(),
            index: segment,
            at_ms,
            priority: 1.0,
            g_n0_m3: Some(g),
            g_n0_lower_m3: 0.9 * g,
            passes: 20,
        }
    }

    /// A report opens an order only where the segment analyzer's rule says one is due, at the time it
    /// became due, and not on evidence from before a grading that was verified since: the rough-road
    /// share of the priority alone, or an estimate above the level whose bound is not, opens nothing.
    #[test]
    fn a_report_opens_an_order_where_one_is_due_and_not_on_older_evidence() {
        let policy = Policy::default();
        let day = [(0, 40, 4000e-6)];
        let mut rough = report(3, 2.0, &day);
        rough.work_order.as_mut().unwrap().due_ms = Some(1234);
        let c = reconcile(&[], &[rough.clone()], &policy);
        assert!(
            matches!(
                c[..],
                [Change::Open {
                    segment: 3,
                    at_ms: 1234,
                    ..
                }]
            ),
            "{c:?}"
        );
        // Priority over 1 (rough-road events), but the rule does not hold: nothing.
        let mut events_only = report(4, 1.8, &day);
        events_only.work_order.as_mut().unwrap().due_ms = None;
        assert!(reconcile(&[], &[events_only], &policy).is_empty());
        // An order of the segment was graded at 5000 and verified (closed): due since 1234 is the road
        // before that grading, so nothing; due again since 6000 is new evidence.
        let closed = WorkOrder {
            id: 1,
            segment: 3,
            route: "ore".into(),
            index: 3,
            state: State::Closed,
            opened_ms: 1000,
            priority: 2.0,
            g_n0_at_open_m3: Some(4000e-6),
            acknowledged_ms: None,
            graded_ms: Some(5000),
            closed_ms: Some(DAY),
            reopen_count: 0,
            evidence: None,
        };
        assert!(reconcile(std::slice::from_ref(&closed), &[rough.clone()], &policy).is_empty());
        rough.work_order.as_mut().unwrap().due_ms = Some(6000);
        let c = reconcile(&[closed], &[rough], &policy);
        assert!(
            matches!(
                c[..],
                [Change::Open {
                    segment: 3,
                    at_ms: 6000,
                    ..
                }]
            ),
            "{c:?}"
        );
    }

    /// Crossings open an order at their sample time (one per segment, none where one is active); the
    /// report then refreshes what a waiting order is judged against, and a done order keeps its own.
    #[test]
    fn crossings_open_at_once_and_reports_refresh_waiting_orders() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("orders.sqlite");
        let crossings = [
            crossing(3, 1000, 3000e-6),
            crossing(3, 5000, 3100e-6),
            crossing(4, 2000, 3000e-6),
        ];
        let opened = open_crossed(&path, &crossings).unwrap();
        assert_eq!(opened.len(), 2, "{opened:?}");
        let store = Store::open(&path).unwrap();
        let o = store.all().unwrap();
        assert_eq!(
            o.iter()
                .map(|o| (o.segment, o.opened_ms))
                .collect::<Vec<_>>(),
            [(3, 1000), (4, 2000)]
        );
        // Again: both segments have an active order.
        assert!(open_crossed(&path, &crossings).unwrap().is_empty());
        // Segment 4's order is graded; the report's later estimate refreshes only segment 3's.
        store.done(2, DAY, None).unwrap();
        let config = haulmon_core::config::Config::default();
        let day = [(0, 40, 4000e-6)];
        let changes = update(
            &path,
            &[],
            &[report(3, 1.3, &day), report(4, 1.3, &day)],
            &config,
        )
        .unwrap();
        assert!(changes.is_empty(), "{changes:?}");
        let o = store.all().unwrap();
        assert_eq!((o[0].priority, o[0].g_n0_at_open_m3), (1.3, Some(4000e-6)));
        assert_eq!((o[1].priority, o[1].g_n0_at_open_m3), (1.0, Some(3000e-6)));
        assert_eq!(o[0].opened_ms, 1000, "the opening time stays");
    }

    #[test]
    fn a_second_writer_waits_for_the_first() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("orders.sqlite");
        let policy = Policy::default();
        let mut daemon = Store::open(&path).unwrap();
        let changes = reconcile(&[], &[report(3, 2.0, &[(0, 40, 4000e-6)])], &policy);
        daemon.apply(&changes).unwrap();
        // An operator's write holds the database for a moment ...
        let holder = Store::open(&path).unwrap();
        holder.conn.execute_batch("BEGIN IMMEDIATE").unwrap();
        let release = std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(300));
            holder.conn.execute_batch("COMMIT").unwrap();
        });
        // ... and the daemon's next change waits for it rather than failing with "database is locked".
        let more = reconcile(
            &daemon.all().unwrap(),
            &[
                report(3, 2.0, &[(0, 40, 4000e-6)]),
                report(5, 2.5, &[(0, 40, 4000e-6)]),
            ],
            &policy,
        );
        assert_eq!(more.len(), 1);
        daemon.apply(&more).unwrap();
        release.join().unwrap();
        assert_eq!(daemon.count().unwrap(), 2);
    }

    /// One open order in a fresh database at `path`.
    fn one_open_order(path: &std::path::Path) {
        let mut store = Store::open(path).unwrap();
        let changes = reconcile(
            &[],
            &[report(3, 2.0, &[(0, 40, 4000e-6)])],
            &Policy::default(),
        );
        store.apply(&changes).unwrap();
    }

    /// Twenty crews acknowledge (then mark done) the same order at once, each over its own connection:
    /// exactly one of each succeeds and leaves one audit event; the others are told the order moved on.
    #[test]
    fn concurrent_crew_actions_on_one_order_succeed_exactly_once() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("orders.sqlite");
        one_open_order(&path);
        for action in ["ack", "done"] {
            let barrier = std::sync::Arc::new(std::sync::Barrier::new(20));
            let results: Vec<Result<WorkOrder, OrderError>> = (0..20)
                .map(|i| {
                    let (path, barrier) = (path.clone(), barrier.clone());
                    std::thread::spawn(move || {
                        let store = Store::open(&path).unwrap();
                        barrier.wait();
                        match action {
                            "ack" => store.acknowledge(1, DAY + i, None),
                            _ => store.done(1, 2 * DAY + i, None),
                        }
                    })
                })
                .collect::<Vec<_>>()
                .into_iter()
                .map(|t| t.join().unwrap())
                .collect();
            let ok = results.iter().filter(|r| r.is_ok()).count();
            assert_eq!(ok, 1, "{action}: {ok} of 20 succeeded");
            for r in results.iter().filter_map(|r| r.as_ref().err()) {
                assert!(
                    matches!(r, OrderError::BadTransition { .. }),
                    "{action}: {r}"
                );
            }
        }
        let history = Store::open(&path).unwrap().history(1).unwrap();
        let states: Vec<&str> = history.iter().map(|(_, s, _)| s.as_str()).collect();
        assert_eq!(states, ["open", "acknowledged", "done"]);
    }

    /// A crew time outside 1970..=9999 is refused, and the order is left as it was.
    #[test]
    fn crew_times_outside_the_calendar_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("orders.sqlite");
        one_open_order(&path);
        let store = Store::open(&path).unwrap();
        for t in [i64::MAX, i64::MIN, -1, LAST_MS + 1] {
            assert!(matches!(
                store.acknowledge(1, t, None),
                Err(OrderError::BadTime(_))
            ));
            assert!(matches!(
                store.done(1, t, None),
                Err(OrderError::BadTime(_))
            ));
        }
        assert_eq!(store.get(1).unwrap().state, State::Open);
        assert_eq!(store.history(1).unwrap().len(), 1);
        // The calendar's last millisecond is a time; an order cannot be acted on then any more (more
        // than a day ahead of the clock, TooFarAhead): before #34's outside check it was taken, and
        // locked the order.
        assert!(check_time(LAST_MS).is_ok());
        assert!(matches!(
            store.acknowledge(1, LAST_MS, None),
            Err(OrderError::TooFarAhead { .. })
        ));
    }

    /// `by` as the audit keeps it: trimmed, 1 to 64 characters (not bytes), no control character. At
    /// 0bddbb9 the store took any text, so that ESC, CR, LF and NUL reached `orders history`.
    #[test]
    fn crew_names_are_one_line_of_at_most_64_characters() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("orders.sqlite");
        one_open_order(&path);
        let store = Store::open(&path).unwrap();
        let forged = [
            "Ann\n2019-07-01T00:00:00Z  closed        forged",
            "Ann\r",
            "\u{1b}[2J\u{1b}[31mAnn",
            "Ann\0",
            "Ann\tB",
            "\u{85}Ann",
            "",
            "   ",
            // Invisible or reordering (found from outside after the first fix).
            "\u{200b}",
            "Ann\u{202e}nnA",
            "Ann\u{2028}Bob",
            "\u{feff}Ann",
            "An\u{2066}n",
        ];
        for by in forged.iter().copied().chain([&*"x".repeat(65)]) {
            for r in [
                store.acknowledge(1, DAY, Some(by)),
                store.done(1, DAY, Some(by)),
            ] {
                assert!(matches!(r, Err(OrderError::BadActor(_))), "{by:?}: {r:?}");
            }
        }
        assert_eq!(store.history(1).unwrap().len(), 1, "nothing recorded");
        // 64 characters of two bytes each (128 bytes) are a name; trimmed before counting.
        let long = "é".repeat(64);
        let o = store.acknowledge(1, DAY, Some(&format!("  {long} ")));
        assert_eq!(o.unwrap().state, State::Acknowledged);
        assert_eq!(store.history(1).unwrap()[1].2, format!("by {long}"));
    }

    /// A crew time before the order opened, or a grading before its acknowledgement, is refused with
    /// both times, to the millisecond (1 ms early read as the same second as the opening before); the
    /// same time is not before. At 0bddbb9 either was recorded.
    #[test]
    fn crew_times_follow_the_orders_timeline() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("orders.sqlite");
        let mut store = Store::open(&path).unwrap();
        open_crossed(&path, &[crossing(3, DAY, 3000e-6)]).unwrap();
        let e = store.acknowledge(1, DAY - 1, None).unwrap_err();
        assert!(matches!(e, OrderError::BeforeTimeline { id: 1, .. }), "{e}");
        let text = e.to_string();
        assert!(
            text.contains("work order 1")
                && text.contains("1970-01-01T23:59:59.999Z")
                && text.contains("opened at 1970-01-02T00:00:00.000Z"),
            "{text}"
        );
        assert!(store.done(1, DAY - 1, None).is_err());
        // Far ahead of the clock and of the order: refused, so that it cannot lock the order.
        let e = store.acknowledge(1, 253_402_300_799_999, None).unwrap_err();
        assert!(matches!(e, OrderError::TooFarAhead { id: 1, .. }), "{e}");
        let now = jiff::Timestamp::now().as_millisecond();
        assert!(matches!(
            store.acknowledge(1, now + 2 * AHEAD_MS, None),
            Err(OrderError::TooFarAhead { .. })
        ));
        assert_eq!(store.get(1).unwrap().state, State::Open);
        store.acknowledge(1, 2 * DAY, None).unwrap();
        let e = store.done(1, 2 * DAY - 1, None).unwrap_err();
        assert!(
            e.to_string()
                .contains("before the order was acknowledged at 1970-01-03"),
            "{e}"
        );
        assert_eq!(store.get(1).unwrap().state, State::Acknowledged);
        assert_eq!(store.done(1, 2 * DAY, None).unwrap().state, State::Done);
        // Reopened: its new opening time is the one that counts.
        store
            .apply(&[Change::Reopen {
                id: 1,
                at_ms: 3 * DAY,
                evidence: "still rough".into(),
                g_n0_m3: None,
            }])
            .unwrap();
        assert!(store.acknowledge(1, 3 * DAY - 1, None).is_err());
        assert!(store.acknowledge(1, 3 * DAY, None).is_ok());
    }

    /// The schema carries its version: a new file is at the latest, a file from before versions were kept
    /// (same tables, user_version 0) is migrated in place with its orders, and a newer file is refused.
    #[test]
    fn the_schema_is_versioned_and_migrated() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("orders.sqlite");
        let version = |p: &std::path::Path| -> i64 {
            Connection::open(p)
                .unwrap()
                .query_row("PRAGMA user_version", [], |r| r.get(0))
                .unwrap()
        };
        one_open_order(&path);
        assert_eq!(version(&path), MIGRATIONS.len() as i64);
        // As today's main left it: the tables without a version.
        Connection::open(&path)
            .unwrap()
            .pragma_update(None, "user_version", 0)
            .unwrap();
        let store = Store::open(&path).unwrap();
        assert_eq!(store.all().unwrap().len(), 1);
        assert_eq!(version(&path), MIGRATIONS.len() as i64);
        drop(store);
        Connection::open(&path)
            .unwrap()
            .pragma_update(None, "user_version", 99)
            .unwrap();
        assert!(matches!(
            Store::open(&path),
            Err(OrderError::UnknownSchema { found: 99, .. })
        ));
        Connection::open(&path)
            .unwrap()
            .pragma_update(None, "user_version", -3)
            .unwrap();
        assert!(matches!(
            Store::open(&path),
            Err(OrderError::UnknownSchema { found: -3, .. })
        ));
    }
}
