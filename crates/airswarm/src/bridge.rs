//! `airswarm bridge`: relays one drone's UDP between its Wi-Fi and the station network (on the
//! Raspberry Pi beside it), or prints the equivalent iptables rules.

use anyhow::{Context, Result};
use clap::Subcommand;
use std::path::PathBuf;

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = false)]
pub struct BridgeArgs {
    #[command(subcommand)]
    pub action: Option<BridgeAction>,
    /// Bridge config (TOML): drone side, station side, faults.
    #[arg(long, global = true)]
    pub config: Option<PathBuf>,
}

#[derive(Subcommand)]
pub enum BridgeAction {
    /// Print the equivalent iptables NAT rules instead of relaying.
    Rules,
}

pub async fn run(args: BridgeArgs) -> Result<()> {
    let path = args.config.context("--config F is required")?;
    let cfg = ::bridge::BridgeConfig::load(&path)?;
    if let Some(BridgeAction::Rules) = args.action {
        print!("{}", cfg.iptables_rules());
        return Ok(());
    }
    let b = ::bridge::Bridge::start(cfg.clone()).await?;
    println!("{}", b.describe(&cfg));
    use std::io::Write;
    let _ = std::io::stdout().flush();
    tokio::signal::ctrl_c()
        .await
        .context("waiting for Ctrl-C")?;
    println!("{}", b.stats().forwarded());
    Ok(())
}
