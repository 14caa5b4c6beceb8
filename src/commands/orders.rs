//! `haulmon orders`: grading work orders in a SQLite file.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use haulmon_engine::orders::{self, Store};

#[derive(Args)]
pub struct OrdersArgs {
    /// The work-order database, as given to `replay --orders`.
    #[arg(long)]
    db: PathBuf,
    #[command(subcommand)]
    action: OrdersAction,
}

#[derive(Subcommand)]
enum OrdersAction {
    /// List the active orders (all with --all).
    List {
        #[arg(long)]
        all: bool,
        #[arg(long)]
        json: bool,
    },
    /// The crew has seen order ID.
    Ack {
        id: i64,
        /// When (RFC 3339, e.g. 2019-07-02T06:00:00Z); default now.
        #[arg(long)]
        at: Option<String>,
        /// Who acknowledged it (recorded in the history).
        #[arg(long)]
        by: Option<String>,
    },
    /// Segment of order ID graded at --at (RFC 3339; default now); the next passes verify it.
    Done {
        id: i64,
        #[arg(long)]
        at: Option<String>,
        /// Who graded it (recorded in the history).
        #[arg(long)]
        by: Option<String>,
    },
    /// The state changes of order ID.
    History { id: i64 },
}

/// `--at` (orders and incidents): RFC 3339 to the millisecond, default now. The message is ours alone:
/// jiff's wording names its parser's internals ("failed to parse year in date"), and what was given is
/// repeated escaped and cut short.
pub(super) fn at_ms(at: Option<String>) -> anyhow::Result<i64> {
    Ok(match at {
        None => jiff::Timestamp::now().as_millisecond(),
        Some(t) => haulmon_core::time::parse_rfc3339_ms(&t).ok_or_else(|| {
            anyhow::anyhow!(
                "--at {}: not a time; give RFC 3339, e.g. 2019-07-02T06:00:00Z or \
                 2019-07-02T06:00:00.250Z",
                haulmon_engine::incident_store::shown(&t)
            )
        })?,
    })
}

impl OrdersArgs {
    pub fn run(self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.db.exists(),
            "{}: no work-order database (replay --orders creates it)",
            self.db.display()
        );
        let store = Store::open(&self.db)?;
        match self.action {
            OrdersAction::List { all, json } => {
                let list: Vec<_> = store
                    .all()?
                    .into_iter()
                    .filter(|o| all || o.state.active())
                    .collect();
                if json {
                    say!("{}\n", serde_json::to_string_pretty(&list)?)?;
                } else {
                    say!("{}", orders::table(&list))?;
                }
            }
            OrdersAction::Ack { id, at, by } => {
                let o = store.acknowledge(id, at_ms(at)?, by.as_deref())?;
                say!("{}", orders::table(&[o]))?;
            }
            OrdersAction::Done { id, at, by } => {
                let o = store.done(id, at_ms(at)?, by.as_deref())?;
                say!("{}", orders::table(&[o]))?;
            }
            OrdersAction::History { id } => {
                store.get(id)?;
                for (t, state, note) in store.history(id)? {
                    let when = jiff::Timestamp::from_millisecond(t)
                        .map_or_else(|_| t.to_string(), |t| format!("{t:.0}"));
                    say!("{when}  {state:<13} {note}\n")?;
                }
            }
        }
        Ok(())
    }
}
