//! The real flights' sticks replayed into a simulated Tello through the real UDP protocol: the
//! simulator runs the response model identified from the telemetry (`airswarm calibrate`), takes
//! off, gets the logged `rc` commands at their logged times, and the velocities in its own state
//! strings are compared with the real drone's (R^2 per axis, in the body frame).

mod common;

use common::start_until;
use geometry::{tello_velocity_in_body, wrap_deg};
use identify::r_squared;
use std::net::UdpSocket;
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

fn log(name: &str) -> identify::Log {
    identify::Log::load(&testdata::shared("tello-telemetry").join(name)).unwrap()
}

/// What one state string said, and when it arrived.
struct Seen {
    at: Instant,
    v: [f64; 2],
    yaw_deg: f64,
}

fn field(s: &str, key: &str) -> Option<f64> {
    s.split(';')
        .find_map(|kv| kv.strip_prefix(key).and_then(|v| v.strip_prefix(':')))
        .and_then(|v| v.trim().parse().ok())
}

/// Replays rows `from..to` of `log` into a simulated drone at `base.1` flying `model`; R^2 of
/// forward, lateral and yaw rate, scored after the first `settle_s`.
fn replay(
    base: &str,
    model: &identify::Response,
    log: &identify::Log,
    from: usize,
    to: usize,
) -> [f64; 3] {
    let file = common::scratch(&format!("replay-{base}.toml"));
    std::fs::write(&file, model.to_toml().unwrap()).unwrap();
    let mut sim = Command::new(env!("CARGO_BIN_EXE_airswarm"));
    sim.args([
        "sim",
        "--drones",
        "1",
        "--bind",
        &format!("{base}.1"),
        "--seed",
        "3",
        "--watchdog-s",
        "30",
        // The response is what is compared; wind and sensor noise would only add scatter.
        "--calm",
        "--response",
    ])
    .arg(&file);
    let _sim = start_until(sim, "drone 1 listening");
    let station = format!("{base}.100");
    let cmd = UdpSocket::bind((station.as_str(), 0)).unwrap();
    cmd.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let drone = format!("{base}.1:8889");
    let state = UdpSocket::bind((station.as_str(), 8890)).unwrap();
    state
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let seen: Arc<Mutex<Vec<Seen>>> = Arc::default();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let reader = {
        let (seen, stop) = (seen.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut buf = [0u8; 2048];
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                if let Ok(n) = state.recv(&mut buf) {
                    let s = String::from_utf8_lossy(&buf[..n]).to_string();
                    if let (Some(x), Some(y), Some(yaw)) =
                        (field(&s, "vgx"), field(&s, "vgy"), field(&s, "yaw"))
                    {
                        seen.lock().unwrap().push(Seen {
                            at: Instant::now(),
                            v: [x / 10.0, y / 10.0],
                            yaw_deg: yaw,
                        });
                    }
                }
            }
        })
    };
    let ask = |text: &str| {
        cmd.send_to(text.as_bytes(), &drone).unwrap();
        let mut buf = [0u8; 256];
        let n = cmd.recv(&mut buf).unwrap();
        String::from_utf8_lossy(&buf[..n]).to_string()
    };
    assert_eq!(ask("command"), "ok");
    assert_eq!(ask("takeoff"), "ok");
    // The logged sticks at their logged times (as the app sent them: zero where it was not).
    let rows = &log.rows[from..to];
    let t0 = Instant::now();
    for r in rows {
        let at = t0 + Duration::from_secs_f64(r.t_s - rows[0].t_s);
        std::thread::sleep(at.saturating_duration_since(Instant::now()));
        let rc = if r.sticks_sent { r.rc } else { [0.0; 4] };
        // No vertical stick: the logs do not identify the vertical axis, and the height stays.
        let text = format!("rc {} {} 0 {}", rc[0] as i32, rc[1] as i32, rc[3] as i32);
        cmd.send_to(text.as_bytes(), &drone).unwrap();
    }
    cmd.send_to(b"rc 0 0 0 0", &drone).unwrap();
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    reader.join().unwrap();
    let _ = std::fs::remove_file(&file);
    let seen = seen.lock().unwrap();
    // Each logged row against the simulated state nearest its time.
    let settle_s = 3.0;
    let (mut fwd, mut lat, mut yaw) = (Vec::new(), Vec::new(), Vec::new());
    for k in 1..rows.len() - 1 {
        let r = &rows[k];
        let rel = r.t_s - rows[0].t_s;
        if rel < settle_s || !r.sticks_sent || r.tof_m <= 0.2 {
            continue;
        }
        let at = t0 + Duration::from_secs_f64(rel);
        let Some(i) = (0..seen.len()).min_by_key(|&i| {
            if seen[i].at > at {
                seen[i].at - at
            } else {
                at - seen[i].at
            }
        }) else {
            continue;
        };
        if i == 0 || i + 1 >= seen.len() {
            continue;
        }
        let [rf, rl] = tello_velocity_in_body([r.v_m_s[0], r.v_m_s[1]], r.yaw_deg);
        let [sf, sl] = tello_velocity_in_body(seen[i].v, seen[i].yaw_deg);
        fwd.push((rf, sf));
        lat.push((rl, sl));
        let real_rate = wrap_deg(rows[k + 1].yaw_deg - rows[k - 1].yaw_deg)
            / (rows[k + 1].t_s - rows[k - 1].t_s);
        let sim_rate = wrap_deg(seen[i + 1].yaw_deg - seen[i - 1].yaw_deg)
            / (seen[i + 1].at - seen[i - 1].at).as_secs_f64();
        yaw.push((real_rate, sim_rate));
    }
    assert!(fwd.len() > 200, "{} samples", fwd.len());
    [r_squared(&fwd), r_squared(&lat), r_squared(&yaw)]
}

/// The `n`-row window of `log` with the most stick on `sticks` while airborne and tracking.
fn busiest(log: &identify::Log, n: usize, sticks: &[usize]) -> usize {
    let score = |k: usize| {
        log.rows[k..k + n]
            .iter()
            .filter(|r| r.sticks_sent && r.tof_m > 0.2)
            .map(|r| sticks.iter().map(|&i| r.rc[i].abs()).sum::<f64>())
            .sum::<f64>()
    };
    (0..log.rows.len() - n)
        .step_by(10)
        .max_by(|a, b| score(*a).total_cmp(&score(*b)))
        .unwrap()
}

/// R^2 of the model simulated offline (no sockets) over the same rows, for comparison (it
/// scores from the first row; the replay from 3 s in, after the simulator's take-off).
fn offline(model: &identify::Response, log: &identify::Log, from: usize, to: usize) -> [f64; 3] {
    let q = identify::evaluate(
        model,
        &identify::Log {
            name: "window".into(),
            rows: log.rows[from..to].to_vec(),
        },
    );
    [
        q.forward.unwrap_or(f64::NAN),
        q.lateral.unwrap_or(f64::NAN),
        q.yaw.unwrap_or(f64::NAN),
    ]
}

#[test]
fn the_real_sticks_replayed_over_udp_move_the_simulator_as_they_moved_the_drone() {
    let tracking = log("tv_telemetry_210325_122021_demo_trackMode.txt");
    let model = identify::identify(std::slice::from_ref(&tracking))
        .unwrap()
        .response;
    // The first minute of tracking (trackMode 2, from take-off on): the app's sticks drive the
    // drone there. (In its trackMode 3 stretch, rows 568-1503, the logged forward stick does not
    // move the drone: no stick response explains it; docs/identify.md.)
    let (from, to) = (170, 770);
    // The other flight, not fitted on, turns only: its yaw, where it turns most. Both flights
    // replay at once (each in real time, to its own simulator).
    let spotlight = log("tv_telemetry_210324_115725_demo_spotlight.txt");
    let other = busiest(&spotlight, 400, &[3]);
    let ([f, l, y], [_, _, other_y]) = std::thread::scope(|s| {
        let second = s.spawn(|| replay("127.0.90", &model, &spotlight, other, other + 400));
        let first = replay("127.0.89", &model, &tracking, from, to);
        (first, second.join().unwrap())
    });
    let [of, ol, oy] = offline(&model, &tracking, from, to);
    eprintln!(
        "fitted flight rows {from}..{to}: R^2 forward {f:.2} (offline {of:.2}), \
         lateral {l:.2} ({ol:.2}), yaw {y:.2} ({oy:.2})"
    );
    assert!(
        f >= 0.6 && l >= 0.5 && y >= 0.75,
        "forward {f:.2}, lateral {l:.2}, yaw {y:.2}"
    );
    let [_, _, oy] = offline(&model, &spotlight, other, other + 400);
    eprintln!(
        "other flight rows {other}..{}: R^2 yaw {other_y:.2} (offline {oy:.2})",
        other + 400
    );
    assert!(other_y >= 0.75, "yaw {other_y:.2}, offline {oy:.2}");
}
