//! The paper's loop end to end through the station library (`station::Station`, what `airswarm
//! run --video --map` runs): a simulated Tello streams what its camera sees, the station
//! relocalizes every decoded picture against a prior map of the room made by the SLAM and flies
//! a mission on those poses alone; the simulator's true pose says where the drone really went.
//!
//! It used to fail (28 % of pictures localized once the drone turned; 2 runs in 20 beside another
//! test binary), most likely because the simulated room repeated each wall photograph 2 m up the
//! wall: a camera at 1-1.2 m saw both copies and a picture could be solved against the wrong one,
//! 2 m off in height. Each wall panel is now one photograph floor to ceiling; see
//! docs/localization.md for the runs that checked it. The map is the SLAM's, not one built at the
//! sweep's true poses: that map's landmarks come from stereo depth alone and gave 5.9 cm APE
//! (20 cm at worst) against the SLAM's 1.3 cm.

use mapping::prior::Placement;
use mapping::session::{Quiet, SessionOptions};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_drone_flies_on_relocalized_video_poses() {
    let dir = testdata::scratch("harness-station-on-vision");
    // The prior map, from the camera alone: a stereo rig circling the room's centre at 1.2 m
    // and the SLAM over its pictures (level rig: z up, z = 0 on the floor it sees). The sweep
    // started at (0.5, 0) facing +x, which the alignment says; no ground truth builds the map.
    let seq = dir.join("room");
    let mut sweep = airswarm_harness::stereo::StereoSweep::new(&seq, 72);
    (sweep.width, sweep.height, sweep.radius_m) = (640, 480, 0.5);
    airswarm_harness::stereo::write(&sweep, &|| {}).expect("rendering the sweep");
    let slam_map = dir.join("slam.map");
    let mut o = SessionOptions::new(&slam_map, &dir.join("slam.tum"));
    o.sequence.euroc = Some(seq);
    mapping::session::run(&o, &Quiet).expect("the SLAM session");
    let map = dir.join("room.map");
    let at = Placement::Transform("0.5,0,0,0".into());
    mapping::prior::align(&slam_map, &map, &at).expect("aligning the map");

    let fleet = sim::Fleet::start(sim::FleetOptions {
        drones: 1,
        bind: [127, 0, 93, 1].into(),
        video: Some("480x360@15".parse().unwrap()),
        ..Default::default()
    })
    .await
    .expect("the simulated Tello");
    let cfg = config::SwarmConfig::parse(
        "[station]\nbind = \"127.0.93.100\"\ncommand_port = 8889\n\n[[drone]]\nid = \"d1\"\naddress = \"127.0.93.1\"\nsdk = \"2.0\"\n",
        "one.toml",
    )
    .unwrap();
    let opts = station::StationOptions {
        poses: station::PoseInputs {
            map: Some(map),
            ..Default::default()
        },
        video: true,
        camera: None,
        speed_m_s: 0.3,
        ros: station::ros::RosSetup::default(),
        dashboard: None,
    };
    let mut said = Vec::new();
    let mut say = |l: String| {
        println!("{l}");
        said.push(l)
    };
    let st = station::Station::open(&cfg, &opts, &mut say)
        .await
        .expect("the station");
    st.connect(&mut say).await;
    let mut mission = st.mission();
    let script =
        "takeoff d1\nwait 3\ngoto d1 0.5 0 1.2\nwait 4\ngoto d1 0.3 0.3 1.0 45\nwait 4\nland d1\n";
    let flown = mission.script(script, &mut say).await;
    st.finish(&mission, &mut say).await.expect("finishing");
    flown.expect("the mission");
    let text = said.join("\n");
    assert!(
        text.contains("d1: at Vec3 { x: 0.3, y: 0.3, z: 1.0 }"),
        "{text}"
    );
    let line = said
        .iter()
        .find(|l| l.starts_with("d1: relocalized"))
        .unwrap_or_else(|| panic!("{text}"));
    let words: Vec<&str> = line.split_whitespace().collect();
    let (ok, n): (f64, f64) = (words[2].parse().unwrap(), words[4].parse().unwrap());
    assert!(n > 50.0 && ok / n >= 0.7, "{line}");

    // Where it really is (it landed where the last goto left it).
    let d = fleet.truth(0).expect("the drone's truth");
    let yaw = d.yaw_rad.to_degrees();
    println!(
        "true pose at the end: {:.3} {:.3} {:.3} yaw {yaw:.1}",
        d.x_m, d.y_m, d.z_m
    );
    assert!(
        (d.x_m - 0.3).abs() < 0.1 && (d.y_m - 0.3).abs() < 0.1,
        "true position {:.3} {:.3}",
        d.x_m,
        d.y_m
    );
    assert!((yaw - 45.0).abs() < 8.0, "true yaw {yaw:.1}");
    assert_eq!(d.motions, ["takeoff", "land"]);
    fleet.shutdown().await;
}
