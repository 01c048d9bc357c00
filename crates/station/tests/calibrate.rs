//! A drone's response identified from the real telemetry through the library
//! (`station::calibrate`): the fit with its quality, the model as TOML that reads back, the other
//! flight scored without fitting on it, the loop margins of both gain sets.

#[test]
fn calibrate_fits_one_real_flight_scores_the_other_and_writes_the_model() {
    let data = testdata::shared("tello-telemetry");
    let fit = [data.join("tv_telemetry_210325_122021_demo_trackMode.txt")];
    let check = [data.join("tv_telemetry_210324_115725_demo_spotlight.txt")];
    let c = airswarm_station::calibrate::calibrate(&fit, &check).expect("calibrating");
    let j = c.to_json();
    let q = j["quality"].as_array().unwrap();
    assert_eq!(q.len(), 2);
    assert_eq!(q[0]["fitted_on"], true);
    assert_eq!(q[1]["fitted_on"], false);
    assert!(q[1]["r2"]["yaw"].as_f64().unwrap() >= 0.85, "{j}");
    let model = identify::Response::from_toml(&c.response.to_toml().unwrap()).unwrap();
    assert_eq!(
        model.forward.delay_s,
        j["model"]["forward"]["delay_s"].as_f64().unwrap()
    );
    // The loop's margins on the fitted drone: the shipped gains keep 50 deg and a gain margin
    // of 2.5 on every axis; the paper's gains make x and y unstable.
    let m = j["margins"].as_array().unwrap();
    assert_eq!(m[0]["gains"], "default");
    for a in m[0]["x_y_z_yaw"].as_array().unwrap() {
        assert!(a["phase_margin_deg"].as_f64().unwrap() >= 50.0, "{a}");
        assert!(a["gain_margin"].as_f64().unwrap() >= 2.5, "{a}");
    }
    assert_eq!(m[1]["gains"], "paper");
    let x = &m[1]["x_y_z_yaw"][0];
    assert!(x["phase_margin_deg"].as_f64().unwrap() < 0.0, "{x}");
    assert!(c.describe().contains("R^2"), "{}", c.describe());

    // A log that is not telemetry is refused with its line, not a panic.
    let bad = testdata::scratch("station-calibrate").join("bad.csv");
    std::fs::write(&bad, "timestamp,trackMode\n1,0\n").unwrap();
    let Err(err) = airswarm_station::calibrate::calibrate(&[bad], &[]) else {
        panic!("a log that is not telemetry was fitted");
    };
    assert!(err.to_string().contains("no column"), "{err}");
}
