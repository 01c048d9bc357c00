//! Monocular SLAM on a real Tello's own camera through the library (`mapping::session` of a
//! Tello recording), scored against the motion capture of the flight (its Motive take's `tello`
//! body, the clock offset searched): the shared flight takes off, hovers, flies 2.4 m ahead and
//! lands. And bad input made from its pictures: a stalled link's repeated pictures, black ones,
//! rows missing, unreadable or out of order, and a drone that never moves.

mod common;

use airswarm_mapping::sequence::RecordedSequence;
use airswarm_mapping::session::SessionOptions;
use common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn flight() -> PathBuf {
    testdata::shared("tello-optitrack-line")
}

/// `slam --tello INPUT --sequential` into `dir/tello.map` (`set` changes the options first):
/// its summary as JSON and what it said, or why it failed.
fn slam_tello(
    dir: &Path,
    input: &Path,
    set: impl FnOnce(&mut SessionOptions),
) -> Result<(Value, String), String> {
    let seq = RecordedSequence {
        tello: Some(input.to_path_buf()),
        ..Default::default()
    };
    let mut o = session(seq, dir, "tello");
    o.sequential = true;
    set(&mut o);
    let notes = Notes::default();
    let s = airswarm_mapping::session::run(&o, &notes).map_err(|e| e.to_string())?;
    let said = notes.0.lock().unwrap().join("\n");
    Ok((serde_json::to_value(s).unwrap(), said))
}

/// The APE of `estimate` against the take's `tello` body, with `alignment`, the clock offset
/// searched within 5 s; as `eval ape --json` prints it.
fn take_ape(estimate: &Path, alignment: Alignment) -> Value {
    let take = flight().join("optitrack.csv");
    let mut c = eval::trajectory::FileComparison::ape(&take, estimate);
    c.motive_body = Some("tello");
    c.options.alignment = alignment;
    c.search_offset_s = Some(5.0);
    let (found, _) = eval::trajectory::compare_files(&c).expect("comparing");
    serde_json::to_value(found).unwrap()
}

/// A grey picture as a PNG file.
fn png(path: &Path, pixels: &[u8], width: usize, height: usize) {
    dataset::write_png(path, pixels, width, height, false).unwrap();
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
    let dir = testdata::scratch("mapping-monocular-real");
    let (s, _) = slam_tello(&dir, &flight(), |_| {}).unwrap();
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

    let metric = take_ape(&dir.join("tello.tum"), Alignment::Se3);
    let sim3 = take_ape(&dir.join("tello.tum"), Alignment::Sim3);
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
    let dir = testdata::scratch("mapping-monocular-peer");
    let peer = dir.join("opencv_vo.tum");
    let script = testdata::project_root().join("crates/mapping/tests/peers/opencv_mono_vo.py");
    let vo = std::process::Command::new(testdata::peer_python())
        .arg(script)
        .arg(flight())
        .arg(&peer)
        .output()
        .expect("running the OpenCV VO");
    assert!(
        vo.status.success(),
        "{}",
        String::from_utf8_lossy(&vo.stderr)
    );
    slam_tello(&dir, &flight(), |o| o.scale = slam::scale::Choice::None).unwrap();
    let ours = take_ape(&dir.join("tello.tum"), Alignment::Sim3);
    let theirs = take_ape(&peer, Alignment::Sim3);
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
    let dir = testdata::scratch("mapping-monocular-mcap");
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
    let (s, _) = slam_tello(&dir, &path, |_| {}).unwrap();
    assert_eq!(s["frames"], frames, "{s}");
    let init = &s["initialization"];
    let tracked_after = s["tracked"].as_u64().unwrap() - 2;
    let frames_after = frames as u64 - init["frame"].as_u64().unwrap() - 1;
    assert!(tracked_after as f64 >= 0.9 * frames_after as f64, "{s}");
    assert_eq!(s["scale"]["sources"][0]["used"], true, "{}", s["scale"]);
    let e = take_ape(&dir.join("tello.tum"), Alignment::Se3);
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
    let black = vec![0u8; 960 * 720];
    for (k, r) in rows.iter().enumerate() {
        let name = format!("p{k:04}");
        if *r == "black" {
            png(&images.join(format!("{name}.png")), &black, 960, 720);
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
    let base = testdata::scratch("mapping-monocular-bad");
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
    let (s, err) = slam_tello(&base, &input, |o| o.scale = slam::scale::Choice::None).unwrap();
    assert_eq!(s["frozen"], 4, "{s}");
    assert_eq!(s["blank"], 2, "{s}");
    assert!(s["scale"]["summary"].as_str().unwrap().starts_with("none"));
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
        let file = still.join(format!("images/s{k:03}.png"));
        png(&file, &noisy, picture.width, picture.height);
        csv.push_str(&format!("/s{k:03},{:.2},0,0,0,80\n", 0.1 * (k + 1) as f64));
    }
    std::fs::write(still.join("state.csv"), csv).unwrap();
    std::fs::copy(flight().join("calib.txt"), still.join("calib.txt")).unwrap();
    let dir = base.join("still_out");
    std::fs::create_dir_all(&dir).unwrap();
    let err = slam_tello(&dir, &still, |_| {}).expect_err("a drone that never moves");
    assert!(err.contains("never initialized"), "{err}");
    assert!(!dir.join("tello.map").exists());
}
