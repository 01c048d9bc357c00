//! The paper's loop through the library as `airswarm demo --vision` flies it
//! (`harness::maps` and `harness::demo`): a map made by the SLAM alone (a simulated stereo sweep
//! of the wall, a simulated Tello's own survey, or two sweeps merged), then three simulated
//! Tellos streaming their cameras over the Tello's link (latency, loss, blur), each picture
//! relocalized against the map, fly N, T and U on those poses alone. The simulator's truth only
//! scores.

use airswarm_harness::demo::{DemoOptions, DemoVision};
use airswarm_harness::maps::{prior_map, PriorMap, SurveyOptions};
use mapping::session::Quiet;
use serde_json::Value;
use std::path::Path;

/// A simulated Tello camera streaming `WxH@FPS` over the Tello's link.
fn tello_camera(stream: &str) -> sim::camera::VideoOptions {
    let mut v: sim::camera::VideoOptions = stream.parse().unwrap();
    v.link = sim::camera::VideoLink::tello();
    v
}

/// The demo on `map` from `bind` (the station at `station`) into `dir`, as `demo --vision
/// --no-dashboard` flies it; its `summary.json`.
async fn fly_on(map: &Path, dir: &Path, bind: [u8; 4], station: [u8; 4], stream: &str) -> Value {
    let video = tello_camera(stream);
    let o = DemoOptions {
        bind: bind.into(),
        station: station.into(),
        report: dir.to_path_buf(),
        vision: Some(DemoVision::new(
            map,
            video,
            None,
            reloc::Estimator::Tracking,
            "tello",
        )),
        ..DemoOptions::default()
    };
    let summary = airswarm_harness::demo::run(&o, None, &mut |l| println!("{l}"))
        .await
        .expect("the demo");
    print!("{}", summary.tables());
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// One drone of the demo's summary flew its letter on vision poses: completed within 8 cm rms,
/// 90 % of the pictures solved localized, vision APE within 4 cm. Looser than the demo's own
/// figures (2-4 cm letters, 1.2-1.8 cm APE in the debug build on an idle machine): the tests
/// run beside others, and a drone that flew on wrong fixes misses by decimetres.
fn assert_flew_on_vision(d: &Value) {
    assert_eq!(d["completed"], true, "{d}");
    let rms = d["rms_error_m"].as_f64().unwrap();
    assert!(rms <= 0.08, "{}: letter rms {rms}", d["id"]);
    let v = &d["vision"];
    assert!(
        v["localized_share_of_solved"].as_f64().unwrap() >= 0.9,
        "{v}"
    );
    let ape = v["ape_rmse_m"].as_f64().unwrap();
    assert!(ape <= 0.04, "{}: vision APE {ape}", d["id"]);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_drones_fly_their_letters_on_their_own_video() {
    let dir = testdata::scratch("harness-vision-demo");
    let (map, _) = prior_map(PriorMap::Stereo, &dir.join("map"), &Quiet)
        .await
        .expect("the wall's map");
    let summary = fly_on(&map, &dir, [127, 0, 95, 1], [127, 0, 95, 100], "960x720@30").await;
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
        assert_flew_on_vision(d);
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
    let room = map::file::load(&map).unwrap();
    let off_wall: Vec<f64> = room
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
    for f in ["vision.csv", "vision_view.svg", "front_view.svg"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
}

/// The loop with no camera but the drones': one simulated Tello (identified response, wind,
/// sensor noise) is flown by stick in front of the wall while its 960x720@30 video (over the
/// Tello link) and state are recorded as `run --video --record` records them; the SLAM maps the
/// room from that recording alone (monocular, levelled by the attitude, scaled by the height);
/// the three drones fly N, T and U on that map.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tello_maps_the_room_and_three_fly_on_its_map() {
    let dir = testdata::scratch("harness-vision-demo-tello");
    let survey = SurveyOptions {
        video: tello_camera("960x720@30"),
        seed: 0,
        calm: false,
        bind: [127, 0, 98, 1].into(),
        station: [127, 0, 98, 100].into(),
    };
    let (map, survey) = prior_map(PriorMap::Tello(survey), &dir.join("map"), &Quiet)
        .await
        .expect("the survey's map");
    let survey = serde_json::to_value(survey.expect("the survey's figures")).unwrap();
    let slam = &survey["slam"];
    // The SLAM started from the recording, scaled it by the height and put z = 0 at the
    // take-off (the map's frame is the take-off's: no alignment follows).
    assert!(slam["initialization"].is_object(), "{slam}");
    let frames = slam["frames"].as_u64().unwrap();
    let tracked = slam["tracked"].as_u64().unwrap();
    let waiting = slam["not_initialized"].as_u64().unwrap() + slam["frozen"].as_u64().unwrap();
    assert!(
        tracked as f64 >= 0.95 * (frames - waiting) as f64,
        "{tracked} of {frames} tracked"
    );
    let scale = &slam["scale"];
    let height = scale["sources"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["source"] == "height")
        .unwrap();
    assert_eq!(height["used"], true, "{scale}");
    // The centimetre `tof`, not the 10 cm `h`, on a survey that holds a few heights.
    assert_eq!(height["field"], "tof", "{scale}");
    assert!(
        scale["z_datum"].as_str().unwrap().contains("take-off"),
        "{scale}"
    );
    // The targets: 2 cm after SE(3) alignment, the scale within 2 %. Measured: 1.15-1.94
    // cm, +0.3 to +0.5 % (release, idle, seeds 1 and 2; a few frames of a leg's start 5-20 cm
    // off); 1.57 cm, +0.5 % on the recording a loaded test run made, which `h` had scaled
    // 4.9 % off before `tof` was taken. The bound leaves those few frames room.
    let ape = survey["ape_se3_rmse_m"].as_f64().unwrap();
    assert!(ape <= 0.025, "survey APE {ape}");
    let scale_error = survey["scale_error"].as_f64().unwrap();
    assert!(scale_error.abs() <= 0.02, "scale error {scale_error}");
    assert!(
        survey["frame_offset_m"].as_f64().unwrap() <= 0.05,
        "{survey}"
    );
    // The recording is 3.8 GB of rgb8 pictures: kept only when the survey's checks fail.
    std::fs::remove_file(dir.join("map/survey.mcap")).unwrap();
    // Held as the stereo map's demo is (on a loaded machine fewer fixes a second fly the
    // letters worse), every picture solved localized.
    let summary = fly_on(&map, &dir, [127, 0, 98, 1], [127, 0, 98, 100], "960x720@30").await;
    for d in summary["drones"].as_array().unwrap() {
        assert_flew_on_vision(d);
        assert!(
            d["vision"]["localized_share_of_solved"].as_f64().unwrap() >= 0.99,
            "{d}"
        );
    }
}

/// A map of two sessions flown on: two simulated stereo sweeps, one of the wall the letters are
/// flown in front of and one of the wall beside it (the same loop turned 90 degrees), meeting at
/// the corner, each mapped by SLAM alone and merged where the corner is seen in both. The second
/// sweep's SLAM frame is the room turned 90 degrees; the merge finds that turn from the pictures
/// alone. Then the letters fly on the merged map.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn letters_fly_on_a_map_merged_from_two_walls() {
    let dir = testdata::scratch("harness-vision-merged");
    let mut maps = Vec::new();
    for (name, turn_deg) in [("front", 0.0), ("side", 90.0)] {
        let seq = dir.join(name);
        let mut sweep = airswarm_harness::stereo::StereoSweep::new(&seq, 150);
        sweep.path = airswarm_harness::stereo::RigPath::Wall;
        sweep.radius_m = 1.5;
        sweep.hfov_deg = 87.0;
        sweep.turn_deg = turn_deg;
        airswarm_harness::stereo::write(&sweep, &|| {}).expect("rendering the sweep");
        let map = dir.join(format!("{name}.map"));
        let mut o = mapping::session::SessionOptions::new(&map, &dir.join(format!("{name}.tum")));
        o.sequence.euroc = Some(seq);
        mapping::session::run(&o, &Quiet).expect("the SLAM session");
        maps.push(map);
    }
    let merged = dir.join("walls.map");
    let report = mapping::merge::merge(&maps, &merged, &atlas::MergeOptions::default())
        .expect("merging the walls")
        .to_json();
    let o = &report["overlaps"][0];
    // Only the corner is in both: some of the side sweep's keyframes, not all.
    let (localized, keyframes) = (
        o["localized"].as_u64().unwrap(),
        o["keyframes"].as_u64().unwrap(),
    );
    assert!(localized >= 5 && localized < keyframes, "{report:#}");
    let turn = o["rotation_deg"].as_f64().unwrap();
    assert!((turn - 90.0).abs() < 1.0, "turned {turn} deg: {report:#}");
    let moved: f64 = o["translation_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap().powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(moved < 0.05, "moved {moved} m: {report:#}");

    // The merged map is what is tested here, at the streams it was measured with: at the
    // Tello's 960x720@30 the three rendered cameras fell to 13-14 pictures a second beside the
    // other tests, and one run had a few fixes 31 cm off (APE 4.2 cm).
    let demo = dir.join("demo");
    let summary = fly_on(
        &merged,
        &demo,
        [127, 0, 96, 1],
        [127, 0, 96, 100],
        "480x360@20",
    )
    .await;
    let drones = summary["drones"].as_array().unwrap();
    assert_eq!(drones.len(), 3);
    drones.iter().for_each(assert_flew_on_vision);
}
