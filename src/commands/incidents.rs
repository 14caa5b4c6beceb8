//! `haulmon incidents`: the incidents a replay or the daemon folded into the work-order database, and
//! what people did about them (acknowledge, snooze).

use std::path::PathBuf;

use super::orders::at_ms;
use clap::{Args, Subcommand};
use haulmon_engine::incident_store::{
    self, shown, IncidentStore, Query, StateFilter, StoredIncident,
};

#[derive(Args)]
pub struct IncidentsArgs {
    /// The work-order database, as given to `replay --orders` or `run --orders`.
    #[arg(long)]
    db: PathBuf,
    #[command(subcommand)]
    action: IncidentsAction,
}

#[derive(Subcommand)]
enum IncidentsAction {
    /// List the open incidents that are not snoozed, most severe first (all, closed and snoozed too,
    /// with --all).
    List {
        #[arg(long)]
        all: bool,
        /// Only this cause.
        #[arg(long, value_parser = ["road", "load", "truck", "sensor"])]
        cause: Option<String>,
        #[arg(long)]
        json: bool,
    },
    /// Incident ID has been seen (recorded with who and when).
    Ack {
        /// The incident's id, as `list` gives it.
        id: String,
        /// When (RFC 3339, e.g. 2019-07-02T06:00:00Z); default now.
        #[arg(long)]
        at: Option<String>,
        /// Who acknowledged it (recorded in the incident's actions).
        #[arg(long)]
        by: Option<String>,
    },
    /// Hide incident ID from the default list until --until (at most 30 days after --at); a record
    /// that raises its severity shows it again.
    Snooze {
        /// The incident's id, as `list` gives it.
        id: String,
        /// Until when: RFC 3339, or a time after --at in hours and minutes (8h, 90m, 36h).
        #[arg(long)]
        until: String,
        /// When (RFC 3339); default now.
        #[arg(long)]
        at: Option<String>,
        /// Who snoozed it (recorded in the incident's actions).
        #[arg(long)]
        by: Option<String>,
    },
    /// Incident ID with its records (the evidence) and the actions taken on it.
    Show {
        /// The incident's id, as `list` gives it.
        id: String,
    },
}

/// `--until`: a time, or a duration after `at_ms`.
fn until_ms(until: &str, at_ms: i64) -> anyhow::Result<i64> {
    if let Some(ms) = haulmon_core::time::parse_rfc3339_ms(until) {
        return Ok(ms);
    }
    let d = until.parse::<jiff::SignedDuration>().map_err(|_| {
        anyhow::anyhow!(
            "--until {}: not a time; give RFC 3339 (2019-07-02T06:00:00Z) or hours and minutes \
             after --at (8h, 90m)",
            shown(until)
        )
    })?;
    Ok(at_ms.saturating_add(d.as_millis().clamp(i64::MIN as i128, i64::MAX as i128) as i64))
}

/// A time of the table's columns, to the second.
fn when(ms: Option<i64>) -> String {
    ms.and_then(|t| jiff::Timestamp::from_millisecond(t).ok())
        .map_or("-".to_string(), |t| format!("{t:.0}"))
}

/// A time people gave (`--at`, `--until`), to the millisecond as recorded.
fn when_ms(ms: Option<i64>) -> String {
    ms.map_or("-".to_string(), haulmon_core::time::format_utc_ms)
}

fn subject(i: &StoredIncident) -> String {
    match (&i.truck, &i.route, i.index, i.segment) {
        (Some(t), ..) => t.clone(),
        (None, Some(r), Some(ix), _) => format!("{r} #{ix}"),
        (None, _, _, Some(s)) => format!("segment {s}"),
        _ => "-".to_string(),
    }
}

/// What people did, in a word or two: acknowledged, snoozed, both or neither.
fn seen(i: &StoredIncident) -> String {
    let mut s = Vec::new();
    if i.acknowledged_ms.is_some() {
        s.push("acked");
    }
    if i.snoozed {
        s.push("snoozed");
    }
    if s.is_empty() {
        "-".into()
    } else {
        s.join("+")
    }
}

/// Incidents as a short table (times UTC).
fn table(list: &[StoredIncident]) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<8} {:<6} {:<6} {:<15} {:<10} {:<20} {:<20} {:>6} {:<13} {:>5}  id / reason",
        "severity",
        "state",
        "cause",
        "kind",
        "subject",
        "opened (UTC)",
        "last (UTC)",
        "alerts",
        "seen",
        "order"
    );
    for i in list {
        let _ = writeln!(
            s,
            "{:<8} {:<6} {:<6} {:<15} {:<10} {:<20} {:<20} {:>6} {:<13} {:>5}  {}\n{:>8} {}",
            i.severity,
            i.state,
            i.cause,
            i.kind,
            subject(i),
            when(Some(i.opened_ms)),
            when(Some(i.last_ms)),
            i.alerts_total,
            seen(i),
            i.work_order.map_or("-".into(), |o| o.to_string()),
            i.id,
            "",
            i.reason
        );
    }
    s
}

impl IncidentsArgs {
    pub fn run(self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.db.exists(),
            "{}: no work-order database (replay --orders creates it)",
            self.db.display()
        );
        let store = IncidentStore::open(&self.db)?;
        match self.action {
            IncidentsAction::List { all, cause, json } => {
                let q = Query {
                    cause: cause.as_deref().and_then(incident_store::parse_cause),
                    state: if all {
                        StateFilter::All
                    } else {
                        StateFilter::Open
                    },
                    snoozed: all,
                    limit: incident_store::MAX_LIST,
                    ..Query::default()
                };
                let (list, matched) = store.list(&q)?;
                if json {
                    say!("{}\n", serde_json::to_string_pretty(&list)?)?;
                } else {
                    say!("{}", table(&list))?;
                    if matched > list.len() {
                        say!("({} more not shown)\n", matched - list.len())?;
                    }
                }
            }
            IncidentsAction::Ack { id, at, by } => {
                let i = store.acknowledge(&id, at_ms(at)?, by.as_deref())?;
                say!("{}", table(&[i]))?;
            }
            IncidentsAction::Snooze { id, until, at, by } => {
                let at = at_ms(at)?;
                let i = store.snooze(&id, at, until_ms(&until, at)?, by.as_deref())?;
                say!("{}", table(&[i]))?;
            }
            IncidentsAction::Show { id } => {
                let i = store.get(&id)?;
                say!("{}", table(std::slice::from_ref(&i)))?;
                if i.acknowledged_ms.is_some() {
                    say!(
                        "acknowledged {} by {}\n",
                        when_ms(i.acknowledged_ms),
                        i.acknowledged_by.as_deref().unwrap_or("-")
                    )?;
                }
                if i.snoozed {
                    say!(
                        "snoozed until {} by {}\n",
                        when_ms(i.snoozed_until_ms),
                        i.snoozed_by.as_deref().unwrap_or("-")
                    )?;
                }
                say!("\nrecords:\n")?;
                for r in store.records(&id)? {
                    let v: serde_json::Value = serde_json::from_str(&r)?;
                    let text = |k: &str| v[k].as_str().unwrap_or("-").to_string();
                    say!(
                        "  {:>3} {:<8} {:<25} {:<8} {:>6} alerts  {}\n",
                        v["seq"].as_u64().unwrap_or(0),
                        text("change"),
                        text("at"),
                        text("severity"),
                        v["alerts_total"].as_u64().unwrap_or(0),
                        text("reason")
                    )?;
                }
                let actions = store.actions(&id)?;
                if !actions.is_empty() {
                    say!("\nactions:\n")?;
                }
                for a in actions {
                    let until = a
                        .until_ms
                        .map_or(String::new(), |u| format!(" until {}", when_ms(Some(u))));
                    say!(
                        "  {}  {:<7} by {}{until}\n",
                        when_ms(Some(a.at_ms)),
                        a.action,
                        a.by.as_deref().unwrap_or("-")
                    )?;
                }
            }
        }
        Ok(())
    }
}
