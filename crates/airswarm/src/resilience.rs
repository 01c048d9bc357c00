//! `airswarm resilience`: the flags of [`harness::resilience`], its progress and its table.

use anyhow::Result;
use clap::Args;
use std::net::{IpAddr, Ipv4Addr};
use std::sync::Arc;

#[derive(Args, Debug, Clone)]
pub struct ResilienceArgs {
    /// Number of seeded runs (one simulated drone each, flown at the same time).
    #[arg(long, default_value_t = 100)]
    pub runs: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Datagram loss in every direction (commands, replies, state).
    #[arg(long, default_value_t = 0.2)]
    pub loss: f64,
    #[arg(long, default_value_t = 50.0)]
    pub delay_ms: f64,
    #[arg(long, default_value_t = 30.0)]
    pub jitter_ms: f64,
    /// A total outage of `outage_s` at the end of every `outage_every_s`.
    #[arg(long, default_value_t = 2.0)]
    pub outage_s: f64,
    #[arg(long, default_value_t = 15.0)]
    pub outage_every_s: f64,
    /// First simulated drone's address (run k uses this + k - 1).
    #[arg(long, default_value = "127.0.40.1")]
    pub bind: Ipv4Addr,
    #[arg(long, default_value = "127.0.41.1")]
    pub station: IpAddr,
    /// Also write the results as JSON here.
    #[arg(long)]
    pub json: Option<std::path::PathBuf>,
}

pub async fn run(args: ResilienceArgs) -> Result<()> {
    let link = faults::FaultProfile {
        loss: args.loss,
        delay_ms: args.delay_ms,
        jitter_ms: args.jitter_ms,
        outage_every_s: (args.outage_s > 0.0).then_some(args.outage_every_s),
        outage_s: args.outage_s,
        ..Default::default()
    };
    println!(
        "{} seeded runs at once: loss {} each way, delay {} +/- {} ms, \
         {} s outage every {} s; mission: {}",
        args.runs,
        args.loss,
        args.delay_ms,
        args.jitter_ms,
        args.outage_s,
        args.outage_every_s,
        harness::resilience::mission().join(", ")
    );
    let opts = harness::resilience::ResilienceOptions {
        runs: args.runs,
        seed: args.seed,
        link,
        bind: args.bind,
        station: args.station,
    };
    let bar = crate::progress::counter(args.runs as u64, "missions");
    let tick = bar.clone();
    let results = harness::resilience::run(&opts, Arc::new(move || tick.inc(1))).await?;
    bar.finish_and_clear();
    println!();
    print!("{}", harness::resilience::table(&results));
    crate::flags::write_json(args.json.as_deref(), &results)?;
    Ok(())
}
