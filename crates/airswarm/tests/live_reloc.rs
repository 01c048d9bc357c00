//! The paper's loop end to end: a simulated Tello streams what its camera sees, `airswarm run
//! --video --map` relocalizes every decoded picture against a prior map of the room and flies on
//! those poses alone; the simulator's true pose says where the drone really went.

mod common;

use common::start_until;
use std::process::Command;

fn airswarm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_airswarm"))
}

// It used to fail (28 % of pictures localized once the drone turned; 2 runs in 20 beside another
// test binary), most likely because the simulated room repeated each wall photograph 2 m up the
// wall: a camera at 1-1.2 m saw both copies and a picture could be solved against the wrong one,
// 2 m off in height (on the ground the vision pose came out at z = 1.99 m). Each wall panel is now
// one photograph floor to ceiling; see docs/localization.md for the runs that checked it.
// The map is the SLAM's, not `map build` at the sweep's true poses: that map's landmarks come
// from stereo depth alone and gave 5.9 cm APE (20 cm at worst) against the SLAM's 1.3 cm.
#[test]
fn a_drone_flies_on_relocalized_video_poses() {
    let dir = common::root().join("target/test-artifacts/live-reloc");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // The prior map, from the camera alone: a stereo rig circling the room's centre at 1.2 m
    // and the SLAM over its pictures (level rig: z up, z = 0 on the floor it sees). The sweep
    // started at (0.5, 0) facing +x, which `map align` says; no ground truth builds the map.
    let seq = dir.join("room");
    assert!(airswarm()
        .args([
            "video",
            "stereo",
            "--frames",
            "72",
            "--size",
            "640x480",
            "--radius-m",
            "0.5",
            "--out"
        ])
        .arg(&seq)
        .status()
        .unwrap()
        .success());
    let slam_map = dir.join("slam.map");
    let st = airswarm()
        .args(["slam", "--euroc"])
        .arg(&seq)
        .arg("--out")
        .arg(&slam_map)
        .arg("--trajectory")
        .arg(dir.join("slam.tum"))
        .status()
        .unwrap();
    assert!(st.success());
    let map = dir.join("room.map");
    let st = airswarm()
        .args(["map", "align"])
        .arg(&slam_map)
        .args(["--transform", "0.5,0,0,0", "--out"])
        .arg(&map)
        .status()
        .unwrap();
    assert!(st.success());

    let mut sim = airswarm();
    sim.args([
        "sim",
        "--drones",
        "1",
        "--bind",
        "127.0.93.1",
        "--video",
        "480x360@15",
        "--truth",
        "127.0.93.100:9993",
    ]);
    let _sim = start_until(sim, "drone 1 listening");
    let config = dir.join("one.toml");
    std::fs::write(&config, "[station]\nbind = \"127.0.93.100\"\ncommand_port = 8889\n\n[[drone]]\nid = \"d1\"\naddress = \"127.0.93.1\"\nsdk = \"2.0\"\n").unwrap();
    let mission = dir.join("mission.txt");
    std::fs::write(
        &mission,
        "takeoff d1\nwait 3\ngoto d1 0.5 0 1.2\nwait 4\ngoto d1 0.3 0.3 1.0 45\nwait 4\nland d1\n",
    )
    .unwrap();
    let out = airswarm()
        .args(["run", "--no-dashboard", "--video", "--config"])
        .arg(&config)
        .arg("--map")
        .arg(&map)
        .arg("--mission")
        .arg(&mission)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("d1: at Vec3 { x: 0.3, y: 0.3, z: 1.0 }"),
        "{text}"
    );
    for l in text
        .lines()
        .filter(|l| l.starts_with("d1: video") || l.starts_with("d1: relocalized"))
    {
        println!("{l}");
    }
    let line = text
        .lines()
        .find(|l| l.starts_with("d1: relocalized"))
        .unwrap_or_else(|| panic!("{text}"));
    let words: Vec<&str> = line.split_whitespace().collect();
    let (ok, n): (f64, f64) = (words[2].parse().unwrap(), words[4].parse().unwrap());
    assert!(n > 50.0 && ok / n >= 0.7, "{line}");

    // Where it really is (it landed where the last goto left it).
    let s = std::net::UdpSocket::bind("127.0.93.100:0").unwrap();
    s.set_read_timeout(Some(std::time::Duration::from_secs(3)))
        .unwrap();
    s.send_to(b"truth?", "127.0.93.100:9993").unwrap();
    let mut buf = vec![0u8; 65536];
    let (k, _) = s.recv_from(&mut buf).unwrap();
    let truth: serde_json::Value = serde_json::from_slice(&buf[..k]).unwrap();
    let d = &truth[0];
    let (x, y, z, yaw) = (
        d["x_m"].as_f64().unwrap(),
        d["y_m"].as_f64().unwrap(),
        d["z_m"].as_f64().unwrap(),
        d["yaw_rad"].as_f64().unwrap().to_degrees(),
    );
    // Landed: the height is the floor's; x, y and yaw are where the last goto left them.
    println!("true pose at the end: {x:.3} {y:.3} {z:.3} yaw {yaw:.1}");
    assert!(
        (x - 0.3).abs() < 0.1 && (y - 0.3).abs() < 0.1,
        "true position {x:.3} {y:.3}"
    );
    assert!((yaw - 45.0).abs() < 8.0, "true yaw {yaw:.1}");
    assert_eq!(d["motions"], serde_json::json!(["takeoff", "land"]));
}
