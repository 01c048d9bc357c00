//! `airswarm worker --map MAP`: a relocalization worker for any host
//! ([`livereloc::worker`] documents what it does; docs/workers.md how to deploy it).

use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(Args, Debug)]
pub struct WorkerArgs {
    /// The prior map; without it the worker takes the one the station publishes (checked by
    /// its MD5).
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Pictures solved at once (its capacity, as the station sees it).
    #[arg(long, default_value_t = 1)]
    pub threads: usize,
    /// Its name among the workers (default: the host's name and the process id).
    #[arg(long)]
    pub name: Option<String>,
    /// The drones' camera calibration (camera_info YAML; default: the Tello's, scaled to the
    /// stream).
    #[arg(long)]
    pub camera: Option<PathBuf>,
    /// `tracking` (from the pose the last fixes predict) or `per-frame` (the paper's way).
    #[arg(long, default_value = "tracking")]
    pub estimator: reloc::Estimator,
    #[command(flatten)]
    pub dds: crate::flags::DdsArgs,
    #[command(flatten)]
    pub lease: crate::flags::LeaseArgs,
    /// Stop after this many seconds (default: at Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
}

pub async fn run(args: WorkerArgs) -> Result<()> {
    let camera = args
        .camera
        .as_deref()
        .map(camera::Camera::load)
        .transpose()?;
    let options = livereloc::worker::WorkerOptions {
        name: args
            .name
            .clone()
            .unwrap_or_else(livereloc::worker::default_name),
        threads: args.threads.max(1),
        map: args.map.clone(),
        camera,
        estimator: args.estimator,
        dds: args
            .lease
            .setup(&args.dds.domain(ros::security::WORKER_ENCLAVE)?),
    };
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    tokio::spawn(async move {
        let _ = tokio::signal::ctrl_c().await;
        flag.store(true, Ordering::Relaxed);
    });
    if let Some(s) = args.duration {
        let flag = stop.clone();
        tokio::spawn(async move {
            tokio::time::sleep(std::time::Duration::from_secs_f64(s.max(0.0))).await;
            flag.store(true, Ordering::Relaxed);
        });
    }
    let started = std::time::Instant::now();
    let report = tokio::task::spawn_blocking(move || {
        livereloc::worker::run(&options, stop, &mut |l| {
            println!("[{:6.2} s] {l}", started.elapsed().as_secs_f64())
        })
    })
    .await
    .context("the worker's thread")??;
    for line in report.lines() {
        println!("{line}");
    }
    Ok(())
}
