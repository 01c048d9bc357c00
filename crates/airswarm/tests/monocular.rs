//! Monocular SLAM on a real Tello's own camera (`slam --tello`), scored against the motion
//! capture of the flight (`eval ape --motive tello`, its clock offset searched): the shared
//! flight takes off, hovers, flies 2.4 m ahead and lands. And bad input made from its pictures:
//! a stalled link's repeated pictures, black ones, rows missing, unreadable or out of order,
//! and a drone that never moves.

mod common;

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn airswarm() -> Command {
    Command::new(env!("CARGO_BIN_EXE_airswarm"))
}

fn flight() -> PathBuf {
    testdata::shared("tello-optitrack-line")
}

fn slam(dir: &Path, input: &Path, extra: &[&str]) -> std::process::Output {
    airswarm()
        .arg("slam")
        .arg("--tello")
        .arg(input)
        .args(["--sequential", "--json", "--out"])
        .arg(dir.join("tello.map"))
        .arg("--trajectory")
        .arg(dir.join("tello.tum"))
        .args(extra)
        .output()
        .expect("run airswarm")
}

/// `eval ape` of the estimate against the take's `tello` body, with `align`, the clock offset
/// searched within 5 s.
fn ape(estimate: &Path, align: &str) -> Value {
    common::json_of(
        airswarm()
            .args(["eval", "ape"])
            .arg(flight().join("optitrack.csv"))
            .arg(estimate)
            .args(["--motive", "tello", "--align", align])
            .args(["--search-offset", "5", "--json"]),
    )
}

/// When the take's tello first moved 3 cm from where it stood, on its own clock.
fn first_motion_take_s() -> f64 {
    let text = std::fs::read_to_string(flight().join("optitrack.csv")).unwrap();
    let take = eval::motive::parse(&text, "tello").unwrap().trajectory;
    let start = take.poses[0].translation_m;
    let i = take
        .poses
        .iter()
        .position(|p| (p.translation_m - start).norm() > 0.03)
        .unwrap();
    take.stamps_s.unwrap()[i]
}

#[test]
fn a_real_tello_flight_is_mapped_from_its_own_camera_at_the_scale_of_its_height() {
    let dir = common::scratch("monocular_real");
    std::fs::create_dir_all(&dir).unwrap();
    let out = slam(&dir, &flight(), &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: Value = serde_json::from_slice(&out.stdout).unwrap();
    let init = &s["initialization"];
    let tracked_after = s["tracked"].as_u64().unwrap() - 2; // the two views it started from
    let frames_after = s["frames"].as_u64().unwrap() - init["frame"].as_u64().unwrap() - 1;
    assert!(
        tracked_after as f64 >= 0.9 * frames_after as f64,
        "{tracked_after} of {frames_after} frames after initialising tracked: {s}"
    );
    // Levelled by the attitude's gravity, scaled by the height (its velocities read in whole
    // dm/s are too coarse, and said so).
    assert!(
        s["up"].as_str().unwrap().starts_with("gravity"),
        "{}",
        s["up"]
    );
    let sources = s["scale"]["sources"].as_array().unwrap();
    let of = |name: &str| sources.iter().find(|x| x["source"] == name).unwrap();
    assert_eq!(of("height")["used"], true, "{}", s["scale"]);
    assert_eq!(of("velocity")["trusted"], false, "{}", s["scale"]);

    let metric = ape(&dir.join("tello.tum"), "se3");
    let sim3 = ape(&dir.join("tello.tum"), "sim3");
    let e = &sim3["evaluation"];
    let rmse = e["rmse"].as_f64().unwrap();
    assert!(rmse <= 0.03, "APE after Sim(3) alignment {rmse} m: {sim3}");
    // The Sim(3) scale is how far the height's scale was from the motion capture's.
    let scale_error = 1.0 / e["scale"].as_f64().unwrap() - 1.0;
    assert!(
        scale_error.abs() <= 0.2,
        "scale from the height {:.1} % off the motion capture",
        100.0 * scale_error
    );
    // Initialised within 2 s of the first motion (the take's clock put on the video's).
    let offset = sim3["offset_s"].as_f64().unwrap();
    let first_motion_s = first_motion_take_s() - offset;
    let init_s = init["stamp_s"].as_f64().unwrap();
    assert!(
        init_s - first_motion_s <= 2.0,
        "initialised at {init_s:.2} s, first motion at {first_motion_s:.2} s"
    );
    eprintln!(
        "initialised {:.2} s after the first motion; {tracked_after}/{frames_after} frames tracked; APE sim3 {:.4} m, se3 (metric) {:.4} m; height scale {:+.1} % off; clock offset {offset:.3} s",
        init_s - first_motion_s,
        rmse,
        metric["evaluation"]["rmse"].as_f64().unwrap(),
        100.0 * scale_error
    );
}

/// The plain OpenCV monocular VO (essential matrix, then PnP; tests/peers/opencv_mono_vo.py)
/// on the same flight, scored the same way: `slam --tello` must do better.
#[test]
fn slam_beats_a_plain_opencv_monocular_vo_on_the_same_flight() {
    let dir = common::scratch("monocular_peer");
    std::fs::create_dir_all(&dir).unwrap();
    let peer = dir.join("opencv_vo.tum");
    common::run_ok(
        Command::new(common::python())
            .arg(common::root().join("crates/airswarm/tests/peers/opencv_mono_vo.py"))
            .arg(flight())
            .arg(&peer),
    );
    let out = slam(&dir, &flight(), &["--scale", "none"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ours = ape(&dir.join("tello.tum"), "sim3");
    let theirs = ape(&peer, "sim3");
    let (a, b) = (
        ours["evaluation"]["rmse"].as_f64().unwrap(),
        theirs["evaluation"]["rmse"].as_f64().unwrap(),
    );
    eprintln!(
        "APE after Sim(3): slam --tello {a:.4} m over {} frames, OpenCV VO {b:.4} m over {}",
        ours["evaluation"]["pairs"], theirs["evaluation"]["pairs"]
    );
    assert!(a < b, "ours {a} m, the OpenCV VO's {b} m");
}

/// The shared flight's pictures and state rows written as `airswarm run --video
/// --record` writes a Tello's (MCAP: `/tello1/image_raw` rgb8, `camera_info` with the same
/// stamp, `flight_data` with the state string, stamped in Unix time): `slam --tello FILE.mcap`
/// maps it as it maps the folder.
#[test]
fn a_recording_as_run_record_writes_it_maps_as_the_folder_does() {
    use ros::msg::{FlightData, Header, Image, Time};
    use ros::record::{QosProfile, Recorder};
    let dir = common::scratch("monocular_mcap");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("tello.mcap");
    let recorder = Recorder::create(&path).unwrap();
    let sensor = QosProfile {
        reliable: false,
        depth: 5,
    };
    let image_ch = recorder.channel::<Image>("/tello1/image_raw", sensor);
    let info_ch = recorder.channel::<ros::msg::CameraInfo>("/tello1/camera_info", sensor);
    let state_ch = recorder.channel::<FlightData>(
        "/tello1/flight_data",
        QosProfile {
            reliable: false,
            depth: 10,
        },
    );
    let camera = dataset::tello::read_calib(&flight().join("calib.txt"), 960, 720).unwrap();
    let base_s = 1_766_400_000.0;
    let text = std::fs::read_to_string(flight().join("state.csv")).unwrap();
    let frames = 211;
    for line in text.lines().skip(1).take(frames) {
        let c: Vec<&str> = line.split(',').collect();
        let num = |i: usize| c[i].parse::<f64>().unwrap();
        let t = base_s + num(1);
        let ns = (t * 1e9) as u64;
        let stamp = Time::from_unix_s(t);
        let header = Header {
            stamp,
            frame_id: "tello1/camera".into(),
        };
        let gray = dataset::read_gray(&flight().join(format!("images{}.jpg", c[0]))).unwrap();
        let image = Image {
            header: header.clone(),
            height: 720,
            width: 960,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 960 * 3,
            data: gray.data.iter().flat_map(|&v| [v, v, v]).collect(),
        };
        recorder.write(image_ch, &image, ns, ns).unwrap();
        let info = ros::camera_info(&camera, 960, 720, header);
        recorder.write(info_ch, &info, ns, ns).unwrap();
        // The recorder logged no tof or baro: the state string carries what the drone said.
        let (pitch, roll, yaw) = (num(4) as i32, num(3) as i32, num(5) as i32);
        let (vgx, vgy, vgz) = (num(6) as i32, num(7) as i32, num(8) as i32);
        let (agx, agy, agz) = (num(9) as f32, num(10) as f32, num(11) as f32);
        let h = num(12) as i32;
        let raw = format!(
            "pitch:{pitch};roll:{roll};yaw:{yaw};vgx:{vgx};vgy:{vgy};vgz:{vgz};templ:60;temph:62;h:{h};bat:80;time:0;agx:{agx:.2};agy:{agy:.2};agz:{agz:.2};\r\n"
        );
        let state = FlightData {
            header: Header {
                stamp,
                frame_id: "tello1/base_link".into(),
            },
            raw,
            sdk: 2,
            pitch,
            roll,
            yaw,
            vgx,
            vgy,
            vgz,
            templ: 60,
            temph: 62,
            tof: 0,
            h,
            bat: 80,
            baro: 0.0,
            time: 0,
            agx,
            agy,
            agz,
            mid: -2,
            x: -200,
            y: -200,
            z: -200,
        };
        recorder.write(state_ch, &state, ns, ns).unwrap();
    }
    recorder.finish().unwrap();
    let out = slam(&dir, &path, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["frames"], frames, "{s}");
    let init = &s["initialization"];
    let tracked_after = s["tracked"].as_u64().unwrap() - 2;
    let frames_after = frames as u64 - init["frame"].as_u64().unwrap() - 1;
    assert!(tracked_after as f64 >= 0.9 * frames_after as f64, "{s}");
    assert_eq!(s["scale"]["sources"][0]["used"], true, "{}", s["scale"]);
    let e = ape(&dir.join("tello.tum"), "se3");
    let rmse = e["evaluation"]["rmse"].as_f64().unwrap();
    assert!(rmse <= 0.03, "metric APE {rmse} m: {e}");
    // The take's clock is found where the recording's Unix time puts it.
    let offset = e["offset_s"].as_f64().unwrap() + base_s;
    assert!(
        offset.abs() < 1.0,
        "offset {offset} s from the Unix base: {e}"
    );
    eprintln!(
        "MCAP: {tracked_after}/{frames_after} tracked after initialising, metric APE {rmse:.4} m"
    );
    // 440 MB of pictures: kept only when the test fails.
    std::fs::remove_file(&path).ok();
}

/// A folder of the flight's pictures (linked, not copied) named by `rows` (picture number or
/// `black`), its state rows as the shared flight's, and its calibration.
fn folder(dir: &Path, rows: &[&str], extra_rows: &str) -> PathBuf {
    let images = dir.join("images");
    std::fs::create_dir_all(&images).unwrap();
    let state = std::fs::read_to_string(flight().join("state.csv")).unwrap();
    let mut lines = state.lines();
    let mut csv = format!("{}\n", lines.next().unwrap());
    let template: Vec<&str> = lines.collect();
    let black = {
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, 960, 720);
        enc.set_color(png::ColorType::Grayscale);
        let mut w = enc.write_header().unwrap();
        w.write_image_data(&vec![0u8; 960 * 720]).unwrap();
        drop(w);
        out
    };
    for (k, r) in rows.iter().enumerate() {
        let name = format!("p{k:04}");
        if *r == "black" {
            std::fs::write(images.join(format!("{name}.png")), &black).unwrap();
        } else {
            std::os::unix::fs::symlink(
                flight().join(format!("images/rec_{r}.jpg")),
                images.join(format!("{name}.jpg")),
            )
            .unwrap();
        }
        let cells: Vec<&str> = template[k % template.len()].split(',').collect();
        csv.push_str(&format!(
            "/{name},{:.3},{}\n",
            0.09 * (k + 1) as f64,
            cells[2..].join(",")
        ));
    }
    csv.push_str(extra_rows);
    std::fs::write(dir.join("state.csv"), csv).unwrap();
    std::fs::copy(flight().join("calib.txt"), dir.join("calib.txt")).unwrap();
    dir.to_path_buf()
}

#[test]
fn repeated_black_missing_and_unordered_input_is_counted_and_a_still_flight_refused() {
    let base = common::scratch("monocular_bad");
    // The take-off and hover, a stalled link (picture 200 five times), two black pictures, then
    // the flight on; and rows naming no picture, an unreadable time, a time gone back.
    let mut rows: Vec<String> = (96..=200).map(|i| format!("{i:04}")).collect();
    rows.extend(std::iter::repeat_n("0200".to_string(), 4));
    rows.extend(["black".to_string(), "black".to_string()]);
    rows.extend((201..=260).map(|i| format!("{i:04}")));
    let names: Vec<&str> = rows.iter().map(String::as_str).collect();
    let input = folder(
        &base.join("in"),
        &names,
        "/nowhere,99.0,0,0,0,0,0,0,0,0,0,0\n/p0001,x,0,0,0,0,0,0,0,0,0,0\n/p0002,0.01,0,0,0,0,0,0,0,0,0,0\n",
    );
    let out = slam(&base, &input, &["--scale", "none"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(s["frozen"], 4, "{s}");
    assert_eq!(s["blank"], 2, "{s}");
    assert!(s["scale"]["summary"].as_str().unwrap().starts_with("none"));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("1 rows unreadable, 1 with no picture, 1 out of order"),
        "{err}"
    );
    assert!(s["tracked"].as_u64().unwrap() > 100, "{s}");

    // A drone that never moves: one of its pictures again and again, each with its own sensor
    // noise (so none is a repeat). No parallax, so no map and a clear error.
    let still = base.join("still");
    std::fs::create_dir_all(still.join("images")).unwrap();
    let picture = dataset::read_gray(&flight().join("images/rec_0150.jpg")).unwrap();
    let mut csv = String::from("Image,Time,roll,pitch,yaw,h\n");
    let mut seed = 1u32;
    for k in 0..40 {
        let noisy: Vec<u8> = picture
            .data
            .iter()
            .map(|&v| {
                seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (v as i32 + (seed >> 30) as i32 - 2).clamp(0, 255) as u8
            })
            .collect();
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, picture.width as u32, picture.height as u32);
        enc.set_color(png::ColorType::Grayscale);
        let mut w = enc.write_header().unwrap();
        w.write_image_data(&noisy).unwrap();
        drop(w);
        std::fs::write(still.join(format!("images/s{k:03}.png")), out).unwrap();
        csv.push_str(&format!("/s{k:03},{:.2},0,0,0,80\n", 0.1 * (k + 1) as f64));
    }
    std::fs::write(still.join("state.csv"), csv).unwrap();
    std::fs::copy(flight().join("calib.txt"), still.join("calib.txt")).unwrap();
    let dir = base.join("still_out");
    std::fs::create_dir_all(&dir).unwrap();
    let out = slam(&dir, &still, &[]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("never initialized"), "{err}");
    assert!(!dir.join("tello.map").exists());
}
