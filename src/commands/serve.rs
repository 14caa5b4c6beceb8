//! `haulmon serve`: the grader feed for a replay folder.

use std::io::Write as _;
use std::net::SocketAddr;
use std::path::PathBuf;

use clap::Args;
use haulmon_feed::{serve, ServeOptions};

#[derive(Args)]
pub struct ServeArgs {
    /// A `haulmon replay` output folder.
    #[arg(long)]
    out: PathBuf,
    /// The work-order database (created if absent).
    #[arg(long)]
    orders: PathBuf,
    /// Address to listen on; anything but loopback needs --token.
    #[arg(long, default_value = "127.0.0.1:8642")]
    bind: SocketAddr,
    /// Required of every request (Authorization: Bearer TOKEN, or ?token=TOKEN).
    #[arg(long)]
    token: Option<String>,
}

impl ServeArgs {
    pub fn run(self) -> anyhow::Result<()> {
        serve(
            ServeOptions {
                out_dir: self.out,
                orders_db: self.orders,
                bind: self.bind,
                token: self.token,
            },
            |addr| {
                // The first line of stdout, for scripts and tests that let the system pick the port.
                println!("listening on http://{addr}/");
                let _ = std::io::stdout().flush();
            },
        )?;
        Ok(())
    }
}
