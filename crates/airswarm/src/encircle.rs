//! `airswarm encircle`: its flags mapped to an [`encircle::Scenario`], flown as
//! [`harness::encircle_report::fly`] says (UDP, lockstep, on vision), its report and tables.

use anyhow::{bail, Context, Result};
use clap::Args;
use encircle::target::Behaviour;
use encircle::Scenario;
use harness::encircle_lockstep as lockstep;
use harness::encircle_report::VISION_POSE_AGE_S;
use harness::encircle_report::{table, EncircleFlight, EncircleSummary, VisionFlight};
use std::net::{IpAddr, Ipv4Addr};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args, Debug, Clone)]
pub struct EncircleArgs {
    #[arg(long, default_value_t = 2)]
    pub pursuers: usize,
    /// hover, walk or evader.
    #[arg(long, default_value = "evader")]
    pub target: Behaviour,
    /// Seconds of encirclement after take-off.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value = "report/encircle")]
    pub report: PathBuf,
    /// Virtual time instead of UDP in real time.
    #[arg(long)]
    pub lockstep: bool,
    /// With --lockstep: run this many seeds from --seed on and print a table.
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    #[arg(long, default_value_t = 20.0)]
    pub range_rate_hz: f64,
    #[arg(long, default_value_t = 0.05)]
    pub range_noise_m: f64,
    /// Fraction of range samples lost.
    #[arg(long, default_value_t = 0.0)]
    pub dropout: f64,
    /// A range bias, simulated and known to the estimator (a calibrated antenna delay).
    #[arg(long, default_value_t = 0.0)]
    pub range_bias_m: f64,
    #[arg(long, default_value_t = 1.2)]
    pub radius_m: f64,
    #[arg(long, default_value_t = 0.4)]
    pub angular_speed_rad_s: f64,
    /// No pursuer may come closer to the target.
    #[arg(long, default_value_t = 0.5)]
    pub safe_distance_m: f64,
    /// First drone's address (UDP mode); drone k is this + k - 1, the target last.
    #[arg(long, default_value = "127.0.2.1")]
    pub bind: Ipv4Addr,
    /// Station address the driver binds.
    #[arg(long, default_value = "127.0.0.1")]
    pub station: IpAddr,
    /// No wind, gusts or sensor noise (the identified response stays).
    #[arg(long)]
    pub calm: bool,
    /// The drone the case study was first tuned on: one 0.25 s lag, no dead time, no wind;
    /// the controller designed for it (for comparison).
    #[arg(long, conflicts_with = "calm")]
    pub ideal: bool,
    /// The pursuers fly on their own simulated video (over the Tello's link) relocalized against
    /// a SLAM map of the room (UDP only); the target is seen only through the ranges.
    #[arg(long, conflicts_with_all = ["lockstep", "ideal"])]
    pub vision: bool,
    /// With --vision: the prior map (default: a stereo circle round the room mapped by the
    /// SLAM into REPORT/map).
    #[arg(long, requires = "vision")]
    pub map: Option<PathBuf>,
    /// With --vision: the pursuers' cameras, WIDTHxHEIGHT@FPS.
    #[arg(long, default_value = "480x360@15", requires = "vision")]
    pub video: sim::camera::VideoOptions,
}

impl EncircleArgs {
    fn scenario(&self, seed: u64) -> Scenario {
        let mut sc = Scenario {
            pursuers: self.pursuers,
            duration_s: self.duration,
            seed,
            ..if self.ideal {
                Scenario::ideal()
            } else {
                Scenario::default()
            }
        };
        sc.target.behaviour = self.target;
        sc.range.rate_hz = self.range_rate_hz;
        sc.range.noise_m = self.range_noise_m;
        sc.range.dropout = self.dropout;
        sc.range.bias_m = self.range_bias_m;
        sc.estimator.range_noise_m = self.range_noise_m;
        sc.estimator.range_bias_m = self.range_bias_m;
        if self.vision {
            // The gains are designed for poses that old.
            sc.encircle = encircle::controller::EncircleConfig::designed_for(
                identify::Response::tello(),
                VISION_POSE_AGE_S,
                sc.control_rate_hz,
            );
        }
        sc.wind = sc.wind && !self.calm;
        sc.encircle.radius_m = self.radius_m;
        sc.encircle.angular_speed_rad_s = self.angular_speed_rad_s;
        sc.encircle.safe_distance_m = self.safe_distance_m;
        sc
    }
}

pub async fn run(args: EncircleArgs) -> Result<()> {
    let wall = Instant::now();
    if args.seeds > 1 && !args.lockstep {
        bail!(
            "--seeds needs --lockstep: a sweep in real time would take {} minutes",
            (args.seeds as f64 * args.duration / 60.0).ceil()
        );
    }
    std::fs::create_dir_all(&args.report)
        .with_context(|| format!("creating {}", args.report.display()))?;
    let mut sc = args.scenario(args.seed);
    sc.validate()?;
    let how = match (args.lockstep, args.vision) {
        (true, _) => EncircleFlight::Lockstep,
        (false, false) => EncircleFlight::Udp {
            bind: args.bind,
            station: args.station,
        },
        (false, true) => EncircleFlight::Vision(VisionFlight {
            map: args.map.clone(),
            report: &args.report,
            video: sim::camera::VideoOptions {
                link: sim::camera::VideoLink::tello(),
                ..args.video
            },
            bind: args.bind,
            station: args.station,
        }),
    };
    println!(
        "encircle: {} pursuers, target {:?}, {} s, \
         ranges at {} Hz with {} m noise and {} dropout; {}",
        sc.pursuers,
        args.target,
        sc.duration_s,
        sc.range.rate_hz,
        sc.range.noise_m,
        sc.range.dropout,
        how.mode()
    );
    let bar = crate::progress::counter(sc.duration_s.ceil() as u64, "encircling (s)");
    let (shown, duration_s) = (bar.clone(), sc.duration_s);
    let at = move |f: f64| shown.set_position((f * duration_s) as u64);
    let slam = crate::progress::Bar::new("slam");
    let flown = harness::encircle_report::fly(&how, &mut sc, &slam, at).await?;
    bar.finish_and_clear();
    if let Some(v) = &flown.vision {
        print!("\n{}", harness::encircle_report::vision_table(v));
    }
    let outcome = flown.outcome;
    let wall_s = wall.elapsed().as_secs_f64();
    let (mode, sent) = (how.mode(), flown.rc_send_errors);
    let summary = EncircleSummary::new(mode, &sc, &outcome, sent, flown.vision.as_deref(), wall_s);
    harness::encircle_report::write_report(&args.report, &summary, &outcome)?;
    print!("{}", table([(args.seed, &outcome)]));
    for e in &outcome.events {
        println!("event: {e}");
    }
    let never = summary.scores.time_to_encircle_s.is_none();
    if args.seeds > 1 {
        let bar = crate::progress::counter(args.seeds, "seeds");
        let more = args.seed + 1..args.seed + args.seeds;
        let mut runs = lockstep::sweep(more, &|s| args.scenario(s), &|| bar.inc(1))?;
        bar.finish_and_clear();
        runs.insert(0, (args.seed, outcome));
        println!();
        print!("{}", table(runs.iter().map(|(s, o)| (*s, o))));
        harness::encircle_report::write_sweep(&args.report, &runs)?;
    }
    let wall_s = wall.elapsed().as_secs_f64();
    println!("report in {} ({wall_s:.1} s)", args.report.display());
    if never {
        bail!("the pursuers never encircled the target");
    }
    Ok(())
}
