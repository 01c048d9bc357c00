//! The swarm command language, one command per line (`#` starts a comment; `SEL` is `all` or
//! ids joined by commas):
//!
//! ```text
//! takeoff SEL | land SEL | emergency SEL | stop SEL
//! goto ID X Y Z [YAW_DEG]          fly there (world frame, metres) and hold
//! letter SEL LETTERS [W H]         upload one letter per drone, in front of where it is
//! traj SEL FILE.csv [DX DY DZ]     upload a trajectory (x_m,y_m,z_m rows); the k-th drone of
//!                                  SEL gets it shifted by k * (DX, DY, DZ): a formation
//! waypoints ID FILE.csv [TOL_M]    fly the file's points one after another (default 5 cm)
//! start SEL                        start uploaded trajectories together; wait for the end
//! wait SECONDS
//! gains KEY=VALUE...               kp_x kp_y kp_z kp_yaw kd_* alpha beta max_speed rate ...
//! status
//! ```
//!
//! [`SwarmCommand::parse`] reads a line; [`Mission`] executes commands against a
//! [`Flight`] and reports progress as lines for the caller to show.

use crate::letters::{self, DEFAULT_SIZE_M};
use crate::{GainEdit, Selection, SwarmError};
use control::trajectory::{ReferencePath, Waypoint};
use control::Target;
use flight::{Flight, FlightError};
use geometry::Vec3;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How close (m) `goto` counts as arrived, and `waypoints` unless its line says otherwise.
pub const ARRIVAL_TOLERANCE_M: f64 = 0.05;
/// How long `goto` may take, and `waypoints` for each of its points, before it fails.
pub const ARRIVAL_TIMEOUT: Duration = Duration::from_secs(30);

/// One line of the language.
#[derive(Debug, Clone, PartialEq)]
pub enum SwarmCommand {
    /// `takeoff SEL`: take off, then hold where the pose says each drone is.
    Takeoff(Selection),
    /// `land SEL`: control loop off, land.
    Land(Selection),
    /// `emergency SEL`: control loop off, motors stopped at once, wherever the drones are.
    Emergency(Selection),
    /// `stop SEL`: end any trajectory and hold where each drone is.
    Stop(Selection),
    /// `goto ID X Y Z [YAW_DEG]`: fly one drone to a point and hold it there.
    Goto {
        /// The drone.
        id: String,
        /// Where to, world frame, metres; yaw 0 unless given.
        target: Target,
    },
    /// `letter SEL LETTERS [W H]`: upload one letter per drone and fly each to its start, for
    /// `start` to fly.
    Letter {
        /// The drones, each getting the next letter (repeating).
        drones: Selection,
        /// Upper case, each a built-in letter.
        letters: Vec<char>,
        /// Width and height of each letter, m ([`DEFAULT_SIZE_M`] unless given).
        size_m: (f64, f64),
    },
    /// `traj SEL FILE.csv [DX DY DZ]`: upload a trajectory file, shifted per drone, for `start`
    /// to fly.
    Trajectory {
        /// The drones; the k-th gets the trajectory shifted by `k * step_m`.
        drones: Selection,
        /// CSV of `x_m,y_m,z_m` rows, world frame.
        file: PathBuf,
        /// Offset between consecutive drones' copies, m (zero unless given).
        step_m: Vec3,
    },
    /// `waypoints ID FILE.csv [TOL_M]`: fly the file's points in order, then hold the last.
    Waypoints {
        /// The drone.
        id: String,
        /// CSV of `x_m,y_m,z_m` rows, world frame.
        file: PathBuf,
        /// How close each point counts as reached, m ([`ARRIVAL_TOLERANCE_M`] unless given).
        tolerance_m: f64,
    },
    /// `start SEL`: start the uploaded trajectories together and wait until the last ends.
    Start(Selection),
    /// `wait SECONDS`: pause the mission (0 s to one day).
    Wait(Duration),
    /// `KEY=VALUE` words, read against the controller's settings when executed.
    Gains(Vec<String>),
    /// `status`: one line per drone (link, battery, state rate, round trip, reference).
    Status,
}

impl SwarmCommand {
    /// One line; `None` for a blank line or a comment.
    pub fn parse(line: &str) -> Result<Option<SwarmCommand>, SwarmError> {
        let line = line.split('#').next().unwrap_or("").trim();
        let w: Vec<&str> = line.split_whitespace().collect();
        let Some(&verb) = w.first() else {
            return Ok(None);
        };
        let syntax = |usage: &str| SwarmError::Syntax(format!("usage: {usage}"));
        let arg = |i: usize, usage: &str| w.get(i).copied().ok_or_else(|| syntax(usage));
        let num = |i: usize, usage: &str| -> Result<f64, SwarmError> {
            let v = arg(i, usage)?;
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| SwarmError::Syntax(format!("{verb}: {v:?} is not a number")))
        };
        let sel = |usage: &str| arg(1, usage).map(Selection::parse);
        let c = match verb {
            "takeoff" => SwarmCommand::Takeoff(sel("takeoff SEL")?),
            "land" => SwarmCommand::Land(sel("land SEL")?),
            "emergency" => SwarmCommand::Emergency(sel("emergency SEL")?),
            "stop" => SwarmCommand::Stop(sel("stop SEL")?),
            "goto" => {
                let u = "goto ID X Y Z [YAW_DEG]";
                SwarmCommand::Goto {
                    id: arg(1, u)?.to_string(),
                    target: Target {
                        position_m: Vec3::new(num(2, u)?, num(3, u)?, num(4, u)?),
                        yaw_deg: if w.len() > 5 { num(5, u)? } else { 0.0 },
                    },
                }
            }
            "letter" => {
                let u = "letter SEL LETTERS [W H]";
                SwarmCommand::Letter {
                    drones: sel(u)?,
                    letters: letters::parse(arg(2, u)?)?,
                    size_m: if w.len() > 3 {
                        (num(3, u)?, num(4, u)?)
                    } else {
                        DEFAULT_SIZE_M
                    },
                }
            }
            "traj" => {
                let u = "traj SEL FILE.csv [DX DY DZ]";
                SwarmCommand::Trajectory {
                    drones: sel(u)?,
                    file: PathBuf::from(arg(2, u)?),
                    step_m: if w.len() > 3 {
                        Vec3::new(num(3, u)?, num(4, u)?, num(5, u)?)
                    } else {
                        Vec3::ZERO
                    },
                }
            }
            "waypoints" => {
                let u = "waypoints ID FILE.csv [TOL_M]";
                SwarmCommand::Waypoints {
                    id: arg(1, u)?.to_string(),
                    file: PathBuf::from(arg(2, u)?),
                    tolerance_m: if w.len() > 3 {
                        num(3, u)?
                    } else {
                        ARRIVAL_TOLERANCE_M
                    },
                }
            }
            "start" => SwarmCommand::Start(sel("start SEL")?),
            "wait" => SwarmCommand::Wait(Duration::from_secs_f64(
                num(1, "wait SECONDS")?.clamp(0.0, 86_400.0),
            )),
            "gains" => SwarmCommand::Gains(w[1..].iter().map(|s| s.to_string()).collect()),
            "status" => SwarmCommand::Status,
            other => return Err(SwarmError::Syntax(format!("unknown command {other:?}"))),
        };
        if let Some(extra) = w.get(c.words()) {
            return Err(SwarmError::Syntax(format!("{verb}: unexpected {extra:?}")));
        }
        Ok(Some(c))
    }

    /// The most words this command takes (for refusing trailing ones).
    fn words(&self) -> usize {
        match self {
            SwarmCommand::Goto { .. } => 6,
            SwarmCommand::Letter { .. } => 5,
            SwarmCommand::Trajectory { .. } => 6,
            SwarmCommand::Waypoints { .. } => 4,
            SwarmCommand::Gains(_) => usize::MAX,
            SwarmCommand::Status => 1,
            _ => 2,
        }
    }
}

/// Executes swarm commands against a flight: the mission runner of `airswarm run`.
pub struct Mission {
    flight: Arc<Flight>,
    /// Peak speed of letters and trajectories.
    pub speed_m_s: f64,
    airborne: Vec<String>,
}

/// One line per drone: `d1: ok` or `d1: FAILED: why`.
pub fn report(results: &[(String, Result<(), FlightError>)], say: &mut impl FnMut(String)) {
    for (id, r) in results {
        match r {
            Ok(()) => say(format!("{id}: ok")),
            Err(e) => say(format!("{id}: FAILED: {e}")),
        }
    }
}

impl Mission {
    /// A runner for `flight`, flying letters and trajectories at `speed_m_s` at the peak.
    pub fn new(flight: Arc<Flight>, speed_m_s: f64) -> Mission {
        Mission {
            flight,
            speed_m_s,
            airborne: Vec::new(),
        }
    }

    /// The drones that took off and have not landed since (the caller lands them at the end).
    pub fn airborne(&self) -> &[String] {
        &self.airborne
    }

    /// Parses and executes one line; progress goes to `say`.
    pub async fn line(
        &mut self,
        line: &str,
        say: &mut impl FnMut(String),
    ) -> Result<(), SwarmError> {
        match SwarmCommand::parse(line)? {
            Some(c) => self.execute(&c, say).await,
            None => Ok(()),
        }
    }

    /// Runs each line read from `input` (a terminal, a socket) as it comes, until it ends or
    /// says `quit`; a line that fails goes to `failed` and the next is read.
    pub async fn interactive<R: tokio::io::AsyncBufRead + Unpin>(
        &mut self,
        input: R,
        say: &mut impl FnMut(String),
        failed: &mut impl FnMut(SwarmError),
    ) -> std::io::Result<()> {
        use tokio::io::AsyncBufReadExt;
        let mut lines = input.lines();
        while let Some(line) = lines.next_line().await? {
            if line.trim() == "quit" {
                break;
            }
            if let Err(e) = self.line(&line, say).await {
                failed(e);
            }
        }
        Ok(())
    }

    /// Runs every line of `script` in order, stopping at the first that fails (its number and
    /// text in the error).
    pub async fn script(
        &mut self,
        script: &str,
        say: &mut impl FnMut(String),
    ) -> Result<(), SwarmError> {
        for (n, line) in script.lines().enumerate() {
            if let Err(e) = self.line(line, say).await {
                return Err(SwarmError::Line {
                    line: n + 1,
                    text: line.trim().to_string(),
                    source: Box::new(e),
                });
            }
        }
        Ok(())
    }

    /// Executes one command; progress goes to `say`. Waits for what the command waits for
    /// (arrival, the trajectories' end, `wait`).
    pub async fn execute(
        &mut self,
        c: &SwarmCommand,
        say: &mut impl FnMut(String),
    ) -> Result<(), SwarmError> {
        let f = &self.flight;
        let ids = f.ids();
        match c {
            SwarmCommand::Takeoff(sel) => {
                let r = f.takeoff(&sel.resolve(&ids)?).await;
                report(&r, say);
                for (id, res) in &r {
                    if res.is_ok() && !self.airborne.contains(id) {
                        self.airborne.push(id.clone());
                    }
                }
                if r.iter().any(|(_, r)| r.is_err()) {
                    return Err(SwarmError::Failed("take-off failed on some drones".into()));
                }
            }
            SwarmCommand::Land(sel) | SwarmCommand::Emergency(sel) => {
                let which = sel.resolve(&ids)?;
                let r = if matches!(c, SwarmCommand::Land(_)) {
                    f.land(&which).await
                } else {
                    f.emergency(&which).await
                };
                report(&r, say);
                self.airborne.retain(|a| !which.contains(a));
            }
            SwarmCommand::Stop(sel) => report(&f.stop(&sel.resolve(&ids)?), say),
            SwarmCommand::Goto { id, target } => {
                f.go_to(id, *target, ARRIVAL_TOLERANCE_M, ARRIVAL_TIMEOUT)
                    .await?;
                say(format!("{id}: at {:?}", target.position_m));
            }
            SwarmCommand::Letter {
                drones,
                letters: chars,
                size_m,
            } => {
                let which = drones.resolve(&ids)?;
                let plans = letters::plan(&which, chars, *size_m, self.speed_m_s, |id| {
                    letters::holding_point(f, id)
                })?;
                for (id, r) in letters::upload_and_go_to_start(f, &plans).await {
                    r?;
                    let ch = plans.iter().find(|p| p.id == id).map_or('?', |p| p.letter);
                    say(format!("{id}: letter {ch} uploaded, waiting at its start"));
                }
            }
            SwarmCommand::Trajectory {
                drones,
                file,
                step_m,
            } => {
                let which = drones.resolve(&ids)?;
                let t = ReferencePath::load_csv(file, self.speed_m_s, 0.0)?;
                for (k, id) in which.iter().enumerate() {
                    let mine = t.shifted(*step_m * k as f64);
                    say(format!(
                        "{id}: {} points from {:.2?}, {:.1} s",
                        mine.knots().len(),
                        mine.start(),
                        mine.duration_s()
                    ));
                    f.upload_trajectory(id, mine)?;
                }
            }
            SwarmCommand::Waypoints {
                id,
                file,
                tolerance_m,
            } => {
                let t = ReferencePath::load_csv(file, self.speed_m_s, 0.0)?;
                let list: Vec<Waypoint> = t
                    .knots()
                    .iter()
                    .map(|k| Waypoint {
                        target: Target {
                            position_m: *k,
                            yaw_deg: 0.0,
                        },
                        tolerance_m: *tolerance_m,
                        tolerance_deg: 5.0,
                    })
                    .collect();
                f.follow(id, &list, ARRIVAL_TIMEOUT).await?;
                say(format!("{id}: {} waypoints reached", list.len()));
            }
            SwarmCommand::Start(sel) => {
                let t = Instant::now();
                let r = f
                    .run_trajectories(&sel.resolve(&ids)?, Duration::from_millis(500))
                    .await;
                report(&r, say);
                say(format!(
                    "trajectories ended after {:.1} s",
                    t.elapsed().as_secs_f64()
                ));
            }
            SwarmCommand::Wait(d) => tokio::time::sleep(*d).await,
            SwarmCommand::Gains(words) => {
                let words: Vec<&str> = words.iter().map(String::as_str).collect();
                let now = f.config().controller;
                let c = GainEdit::from_words(&words, &now)?.apply(&now)?;
                f.set_controller(c);
                say("gains set".into());
            }
            SwarmCommand::Status => {
                for id in &ids {
                    let Some(d) = f.drone(id) else { continue };
                    let st = d.link_stats();
                    let bat = d
                        .telemetry()
                        .map_or("-".into(), |s| s.telemetry.battery_pct.to_string());
                    let r = f
                        .reference(id)
                        .map_or("off".into(), |r| format!("{:.2?}", r.target.position_m));
                    say(format!(
                        "{id}: {:?} battery {bat}% state {:.1} Hz rtt {} ms reference {r}",
                        st.connection,
                        st.state_rate_hz,
                        st.rtt_p50_ms.map_or("-".into(), |v| format!("{v:.1}"))
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(line: &str) -> SwarmCommand {
        SwarmCommand::parse(line).unwrap().unwrap()
    }

    #[test]
    fn every_verb_parses_with_its_defaults() {
        assert_eq!(
            parse("takeoff all"),
            SwarmCommand::Takeoff(Selection::parse("all"))
        );
        assert_eq!(
            parse("land d1,d2  # done"),
            SwarmCommand::Land(Selection::Many(vec!["d1".into(), "d2".into()]))
        );
        assert_eq!(
            parse("goto d1 1 2 1.5"),
            SwarmCommand::Goto {
                id: "d1".into(),
                target: Target {
                    position_m: Vec3::new(1.0, 2.0, 1.5),
                    yaw_deg: 0.0
                }
            }
        );
        assert_eq!(
            parse("letter all ntu"),
            SwarmCommand::Letter {
                drones: Selection::parse("all"),
                letters: vec!['N', 'T', 'U'],
                size_m: DEFAULT_SIZE_M
            }
        );
        assert_eq!(
            parse("traj all f.csv 0 1 0"),
            SwarmCommand::Trajectory {
                drones: Selection::parse("all"),
                file: "f.csv".into(),
                step_m: Vec3::new(0.0, 1.0, 0.0)
            }
        );
        assert_eq!(
            parse("waypoints d2 w.csv"),
            SwarmCommand::Waypoints {
                id: "d2".into(),
                file: "w.csv".into(),
                tolerance_m: ARRIVAL_TOLERANCE_M
            }
        );
        assert_eq!(
            parse("wait 1.5"),
            SwarmCommand::Wait(Duration::from_millis(1500))
        );
        assert_eq!(
            parse("gains kp_x=1 rate=20"),
            SwarmCommand::Gains(vec!["kp_x=1".into(), "rate=20".into()])
        );
        assert_eq!(parse("status"), SwarmCommand::Status);
        assert_eq!(SwarmCommand::parse("   # only a comment").unwrap(), None);
    }

    #[test]
    fn malformed_lines_get_a_reason_not_a_guess() {
        for (line, why) in [
            ("fly all", "unknown command"),
            ("takeoff", "usage: takeoff SEL"),
            ("goto d1 1 2", "usage: goto"),
            ("goto d1 1 x 2", "\"x\" is not a number"),
            ("goto d1 1 2 NaN", "is not a number"),
            ("letter all NQ", "no built-in letter 'Q'"),
            ("land all now", "unexpected \"now\""),
            ("wait", "usage: wait"),
        ] {
            let e = SwarmCommand::parse(line).unwrap_err().to_string();
            assert!(e.contains(why), "{line:?}: {e}");
        }
    }
}
