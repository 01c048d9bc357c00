//! `airswarm bench`: the flags of [`harness::bench`] and its table.

use anyhow::{bail, Context, Result};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub only: Option<BenchOnly>,
    /// Real state strings (`time<TAB>state` per line).
    #[arg(long, default_value = "../shared/data/tello-state/states_raw.txt")]
    pub states: PathBuf,
    /// A EuRoC folder whose real IMU samples the stereo-inertial rows integrate.
    #[arg(long, default_value = "../shared/data/euroc-v1-01-micro")]
    pub imu_euroc: PathBuf,
    /// A Tello flight folder whose pictures the monocular rows track.
    #[arg(long, default_value = "../shared/data/tello-optitrack-line")]
    pub tello_flight: PathBuf,
    /// Seconds the simulator's CPU is measured over.
    #[arg(long, default_value_t = 10.0)]
    pub sim_seconds: f64,
    /// Also write the results as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(clap::Subcommand, Debug)]
pub enum BenchOnly {
    /// Recording input: a folder against the same recording as ROS 2 bags (both storages),
    /// read alone and mapped (`slam --sequential`), median of --runs.
    Input(InputArgs),
    /// The vision demo relocalized in this process and on workers over ROS 2, side by side:
    /// pose age, poses a second, solving cost, video bandwidth per drone.
    Workers(WorkersBenchArgs),
}

#[derive(Args, Debug)]
pub struct WorkersBenchArgs {
    /// The prior map; default: the demo's stereo sweep, mapped into --report.
    #[arg(long)]
    map: Option<PathBuf>,
    #[arg(long, default_value_t = 6)]
    drones: usize,
    /// Each drone's stream, WIDTHxHEIGHT@FPS.
    #[arg(long, default_value = "480x360@15")]
    video: sim::camera::VideoOptions,
    /// The video link.
    #[arg(long, value_enum, default_value = "tello")]
    video_link: crate::flags::LinkKind,
    /// Workers on the remote path (in this process, each on its own participant).
    #[arg(long, default_value_t = 2)]
    workers: usize,
    /// Threads of each worker.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[command(flatten)]
    dds: crate::flags::DdsArgs,
    #[command(flatten)]
    lease: crate::flags::LeaseArgs,
    /// Where both demos' reports go.
    #[arg(long, default_value = "report/bench-workers")]
    report: PathBuf,
}

#[derive(Args, Debug)]
pub struct InputArgs {
    /// A EuRoC folder, or a TUM folder with --camera.
    #[arg(long, conflicts_with = "tum")]
    euroc: Option<PathBuf>,
    #[arg(long)]
    tum: Option<PathBuf>,
    #[arg(long)]
    camera: Option<PathBuf>,
    /// The same recording as bags (repeat: one per storage).
    #[arg(long, required = true)]
    bag: Vec<PathBuf>,
    #[arg(long, default_value = "all")]
    frames: dataset::FrameSpec,
    #[arg(long, default_value_t = 3)]
    runs: usize,
}

pub async fn run(args: BenchArgs) -> Result<()> {
    if let Some(BenchOnly::Workers(a)) = args.only {
        return workers(a).await;
    }
    if let Some(BenchOnly::Input(a)) = args.only {
        let folder = match (a.euroc, a.tum, a.camera) {
            (Some(dir), None, _) => recording::Recording::Euroc { dir },
            (None, Some(dir), Some(camera)) => recording::Recording::Tum { dir, camera },
            _ => bail!("give --euroc DIR, or --tum DIR --camera FILE"),
        };
        print!(
            "{}",
            harness::bench::input_bench(folder, &a.bag, &a.frames, a.runs.max(1))?
        );
        return Ok(());
    }
    let o = harness::bench::BenchOptions {
        states: args.states,
        imu_euroc: args.imu_euroc,
        tello_flight: args.tello_flight,
        sim_seconds: args.sim_seconds,
        airswarm: std::env::current_exe().context("finding this program")?,
    };
    let spin = indicatif::ProgressBar::new_spinner().with_message("benchmarks");
    spin.enable_steady_tick(std::time::Duration::from_millis(200));
    let rows = harness::bench::all(&o, &|line| spin.suspend(|| eprintln!("{line}"))).await?;
    spin.finish_and_clear();
    println!();
    print!("{}", harness::bench::table(&rows));
    crate::flags::write_json(args.json.as_deref(), &rows)?;
    Ok(())
}

async fn workers(a: WorkersBenchArgs) -> Result<()> {
    let how = match &a.map {
        Some(m) => harness::maps::PriorMap::File(m.clone()),
        None => harness::maps::PriorMap::Stereo,
    };
    let bar = crate::progress::Bar::new("slam");
    let (map, _) = harness::maps::prior_map(how, &a.report.join("map"), &bar).await?;
    let video = sim::camera::VideoOptions {
        link: a.video_link.link(a.seed),
        ..a.video
    };
    let link = format!("{:?}", a.video_link).to_lowercase();
    let letters: Vec<char> = "NTU".chars().cycle().take(a.drones).collect();
    let demo = harness::demo::DemoOptions {
        drones: a.drones,
        letters,
        seed: a.seed,
        vision: Some(harness::demo::DemoVision::new(
            &map,
            video,
            None,
            reloc::Estimator::Tracking,
            &link,
        )),
        report: a.report.clone(),
        ..Default::default()
    };
    let o = harness::workers_bench::WorkersBench {
        demo,
        workers: a.workers,
        threads: a.threads,
        dds: a
            .lease
            .setup(&a.dds.domain(ros::security::STATION_ENCLAVE)?),
    };
    let rows = harness::workers_bench::run(&o, &mut |l| eprintln!("{l}")).await?;
    print!("{}", harness::workers_bench::table(&rows));
    Ok(())
}
