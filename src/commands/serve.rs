//! `haulmon serve`: the grader feed for a replay folder.

use std::net::SocketAddr;
use std::path::PathBuf;

use clap::Args;
use haulmon_feed::{serve, ServeOptions};

use super::ConfigFile;

#[derive(Args)]
pub struct ServeArgs {
    /// Limits and caps come from its `[feed]` section.
    #[command(flatten)]
    config: ConfigFile,
    /// A `haulmon replay` output folder.
    #[arg(long)]
    out: PathBuf,
    /// The work-order database (created if absent).
    #[arg(long)]
    orders: PathBuf,
    /// Address to listen on (default: feed.bind); anything but loopback needs a token.
    #[arg(long)]
    bind: Option<SocketAddr>,
    /// Required of every request (Authorization: Bearer TOKEN, the dashboard's cookie, or ?token=TOKEN
    /// on its first load). Default: HAULMON_FEED_TOKEN, then feed.token.
    #[arg(long)]
    token: Option<String>,
}

impl ServeArgs {
    pub fn run(self) -> anyhow::Result<()> {
        let config = self.config.load()?;
        let bind = match self.bind {
            Some(b) => b,
            None => config.feed.bind.parse().map_err(|_| {
                anyhow::anyhow!(
                    "feed.bind `{}` is not an address (give --bind)",
                    config.feed.bind
                )
            })?,
        };
        serve(
            ServeOptions {
                out_dir: self.out,
                orders_db: self.orders,
                bind,
                token: self
                    .token
                    .or_else(|| haulmon_feed::token_from(&config.feed)),
                view: haulmon_feed::View::of(&config),
                config: config.feed,
            },
            |addr| {
                // The first line of stdout, for scripts and tests that let the system pick the port.
                // The server runs on without it: its address is in the log too.
                if let Err(e) = say!("listening on http://{addr}/\n") {
                    tracing::warn!("{e}");
                }
            },
        )?;
        Ok(())
    }
}
