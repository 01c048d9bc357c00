//! `airswarm bench`: state parsing rate, driver overhead, simulator load.

use anyhow::Result;
use clap::Args;

#[derive(Args, Debug)]
pub struct BenchArgs {}

pub async fn run(_args: BenchArgs) -> Result<()> {
    Ok(())
}
