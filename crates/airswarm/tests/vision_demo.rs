//! `airswarm demo --vision`, the paper's loop for three drones: the SLAM maps the wall from a
//! simulated stereo sweep (no ground truth builds it), three simulated Tellos stream their
//! cameras over the Tello's link (latency, loss, blur), each picture is relocalized against the
//! map and the drones fly N, T and U on those poses alone. The simulator's truth only scores.

mod common;

#[test]
fn three_drones_fly_their_letters_on_their_own_video() {
    let dir = common::root().join("target/test-artifacts/vision-demo");
    let summary = common::vision_demo(&dir, &["--bind", "127.0.95.1", "--station", "127.0.95.100"]);
    assert!(
        summary["pose_source"]
            .as_str()
            .unwrap()
            .starts_with("vision"),
        "{summary}"
    );
    let drones = summary["drones"].as_array().unwrap();
    assert_eq!(drones.len(), 3);
    for d in drones {
        common::assert_flew_on_vision(d);
        let v = &d["vision"];
        let solved = v["pictures_solved"].as_u64().unwrap();
        let decoded = v["pictures_decoded"].as_u64().unwrap();
        // At least one fix a second over the flight: how many more depends on the machine's
        // speed (about 950 of 960x720@30 idle in release); the letters and the APE checked
        // above score what the loop made of them.
        assert!(solved >= 30 && solved <= decoded, "{v}");
        // Every picture decoded is either solved or counted as skipped.
        assert_eq!(
            solved + v["pictures_skipped"].as_u64().unwrap(),
            decoded,
            "{v}"
        );
    }
    // The SLAM's landmarks on the wall the drones face (x = 4 m in the room) lie on it: scored
    // against the room's geometry, which never built the map. 1.1 cm rms on an idle machine.
    let map = map::file::load(&dir.join("map/room.map")).unwrap();
    let off_wall: Vec<f64> = map
        .landmarks
        .iter()
        .map(|l| l.position_w)
        .filter(|p| p[0] > 3.6 && p[0] < 4.4 && p[1].abs() < 3.5 && p[2] > 0.2 && p[2] < 2.8)
        .map(|p| p[0] - 4.0)
        .collect();
    let rms = (off_wall.iter().map(|d| d * d).sum::<f64>() / off_wall.len() as f64).sqrt();
    assert!(
        off_wall.len() > 300 && rms < 0.025,
        "{} wall landmarks, {rms} m rms off the wall",
        off_wall.len()
    );
    for f in [
        "vision.csv",
        "vision_view.svg",
        "front_view.svg",
        "map/room.map",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
}
