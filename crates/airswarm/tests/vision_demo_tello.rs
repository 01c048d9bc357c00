//! `airswarm demo --vision --mapper tello`: the paper's loop with no camera but the drones'.

mod common;

/// `airswarm demo --vision --mapper tello`, the loop with no camera but the drones': one
/// simulated Tello (identified response, wind, sensor noise) is flown by stick in front of the
/// wall while its 960x720@30 video (over the Tello link) and state are recorded as
/// `run --video --record` records them; `slam --tello` maps the room from that recording
/// alone (monocular, levelled by the attitude, scaled by the height); the three drones fly
/// N, T and U on that map. The simulator's truth only scores.
#[test]
fn a_tello_maps_the_room_and_three_fly_on_its_map() {
    let dir = common::root().join("target/test-artifacts/vision-demo-tello");
    let summary = common::vision_demo(
        &dir,
        &[
            "--mapper",
            "tello",
            "--bind",
            "127.0.98.1",
            "--station",
            "127.0.98.100",
        ],
    );
    let survey = &summary["survey"];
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
    // Held as the stereo map's demo is (on a loaded machine fewer fixes a second fly the
    // letters worse), every picture solved localized.
    for d in summary["drones"].as_array().unwrap() {
        common::assert_flew_on_vision(d);
        assert!(
            d["vision"]["localized_share_of_solved"].as_f64().unwrap() >= 0.99,
            "{d}"
        );
    }
    // The recording is 3.8 GB of rgb8 pictures: kept only when the test fails.
    std::fs::remove_file(dir.join("map/survey.mcap")).unwrap();
}
