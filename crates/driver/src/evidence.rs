//! What the state stream says about a motion command whose reply has not come: did the drone
//! start it, and has it finished? This is how a lost command is told from a lost reply without
//! ever performing a motion twice: a motion is sent again only after the state stream showed, for
//! long enough, that the drone never started it.

use tello::{Command, Direction, State};

/// Evidence that the drone started `cmd`, comparing a state after sending with the one before.
pub fn started(cmd: &Command, before: &State, now: &State) -> bool {
    let v = now.velocity_m_s;
    // 0.2 m/s: a hovering Tello's state shows +/-0.1 m/s of drift now and then.
    let moving = v.iter().any(|c| c.abs() >= 0.2);
    let turned = geometry::wrap_deg(f64::from(now.yaw_deg - before.yaw_deg)).abs() >= 3.0;
    let climbed = (now.height_m - before.height_m).abs() >= 0.15;
    match cmd {
        // Motors on: the motor clock runs, then the drone climbs.
        Command::Takeoff | Command::ThrowFly => {
            now.motor_time_s > before.motor_time_s || now.height_m >= 0.15
        }
        Command::Land => v[2] >= 0.2 || now.height_m <= before.height_m - 0.15,
        _ => moving || turned || climbed,
    }
}

/// Two consecutive states both moving at 0.1 m/s or more along the same axis and sense: the
/// slow start of a motion, below the one-sample threshold.
pub fn creeping(prev: &State, now: &State) -> bool {
    (0..3).any(|i| {
        let (a, b) = (prev.velocity_m_s[i], now.velocity_m_s[i]);
        a.abs() >= 0.1 && b.abs() >= 0.1 && a.signum() == b.signum()
    })
}

/// A lower bound on how long `cmd` takes at `speed_cm_s` (the whole trip at cruise speed, no
/// time to accelerate): a gap in the state stream at least this long could hide the whole
/// motion. Turns, take-off and landing leave lasting marks (yaw, height, motor clock), so no gap
/// hides them.
pub fn shortest_duration_s(cmd: &Command, speed_cm_s: f64) -> f64 {
    let at = |d: i32, v: f64| f64::from(d.abs()) / v.max(10.0);
    let s = match cmd {
        Command::Move {
            direction: Direction::Up | Direction::Down,
            ..
        } => f64::INFINITY,
        Command::Move { distance_cm, .. } => at(*distance_cm, speed_cm_s),
        Command::Go {
            x_cm,
            y_cm,
            speed_cm_s,
            ..
        } => at((*x_cm).abs().max(y_cm.abs()), f64::from(*speed_cm_s)),
        Command::Curve {
            p1_cm, speed_cm_s, ..
        } => at(p1_cm[0].abs().max(p1_cm[1].abs()), f64::from(*speed_cm_s)),
        _ => f64::INFINITY,
    };
    s.max(0.4)
}

/// True when two consecutive states show the drone holding still.
pub fn still(prev: &State, now: &State) -> bool {
    now.velocity_m_s.iter().all(|c| c.abs() <= 0.1)
        && geometry::wrap_deg(f64::from(now.yaw_deg - prev.yaw_deg)).abs() <= 1.0
}

/// Seconds after sending before a drone that shows no sign of the motion is taken not to have
/// received it.
pub fn start_window_s(cmd: &Command) -> f64 {
    match cmd {
        Command::Takeoff | Command::ThrowFly => 3.0,
        _ => 1.5,
    }
}

/// Seconds of stillness after which a started motion is taken as finished. Longer than the
/// hover a drone holds before it answers (about 3 s after take-off).
pub fn settle_window_s(cmd: &Command) -> f64 {
    match cmd {
        Command::Takeoff | Command::ThrowFly => 4.0,
        _ => 1.5,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(v: [f64; 3], yaw: i32, h: f64, t: i32) -> State {
        let mut s = State::parse(b"pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:0;templ:60;temph:62;tof:10;h:0;bat:90;baro:1.00;time:0;agx:0.00;agy:0.00;agz:-1000.00;").unwrap();
        s.velocity_m_s = v;
        s.yaw_deg = yaw;
        s.height_m = h;
        s.motor_time_s = t;
        s
    }

    #[test]
    fn tells_a_started_motion_from_a_hover() {
        let hover = state([0.0, 0.1, 0.0], 10, 0.8, 20);
        let fwd = Command::Move {
            direction: tello::Direction::Forward,
            distance_cm: 50,
        };
        assert!(
            !started(&fwd, &hover, &state([0.1, 0.0, 0.0], 11, 0.8, 21)),
            "drift is not motion"
        );
        assert!(started(&fwd, &hover, &state([0.3, 0.0, 0.0], 10, 0.8, 21)));
        let cw = Command::Rotate {
            rotation: tello::Rotation::Clockwise,
            angle_deg: 90,
        };
        assert!(started(&cw, &hover, &state([0.0; 3], 14, 0.8, 21)));
        assert!(
            started(
                &cw,
                &state([0.0; 3], 178, 0.8, 0),
                &state([0.0; 3], -178, 0.8, 0)
            ),
            "across 180"
        );
        let ground = state([0.0; 3], 0, 0.0, 5);
        assert!(!started(&Command::Takeoff, &ground, &ground));
        assert!(started(
            &Command::Takeoff,
            &ground,
            &state([0.0; 3], 0, 0.0, 6)
        ));
        assert!(started(
            &Command::Land,
            &hover,
            &state([0.0, 0.0, 0.3], 10, 0.7, 21)
        ));
        assert!(still(&hover, &state([0.1, 0.0, -0.1], 10, 0.8, 21)));
        assert!(!still(&hover, &state([0.2, 0.0, 0.0], 10, 0.8, 21)));
    }
}
