//! The simulated camera: after `streamon` a simulated drone streams rendered H.264 to the
//! client's video port as a Tello does, and what it shows follows its true pose; a simulated
//! Anafi serves the same room over RTSP/RTP, read by ffmpeg and by our own receiver alike.

mod common;

use common::start_until;
use std::net::UdpSocket;
use std::process::Command;
use std::time::Duration;

fn ask(s: &UdpSocket, cmd: &str) -> String {
    s.send_to(cmd.as_bytes(), "127.0.82.1:8889").unwrap();
    let mut buf = [0u8; 256];
    let (n, _) = s
        .recv_from(&mut buf)
        .unwrap_or_else(|e| panic!("{cmd}: no reply: {e}"));
    String::from_utf8_lossy(&buf[..n]).into_owned()
}

fn mean_abs_diff(a: &[u8], b: &[u8]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (*x as f64 - *y as f64).abs())
        .sum::<f64>()
        / a.len() as f64
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_simulated_drone_streams_what_its_camera_sees_after_streamon() {
    let mut sim = Command::new(env!("CARGO_BIN_EXE_airswarm"));
    sim.args([
        "sim",
        "--drones",
        "1",
        "--bind",
        "127.0.82.1",
        "--video",
        "320x240@15",
    ]);
    let _sim = start_until(sim, "drone 1 listening");
    let rx = video::receiver::Receiver::start("127.0.82.100:11111".parse().unwrap())
        .await
        .unwrap();
    let client = UdpSocket::bind("127.0.82.100:0").unwrap();
    client
        .set_read_timeout(Some(Duration::from_secs(15)))
        .unwrap();
    assert_eq!(ask(&client, "command"), "ok");
    assert!(rx.latest().is_none(), "no video before streamon");
    assert_eq!(ask(&client, "streamon"), "ok");
    let mut frames = rx.subscribe();
    let first = tokio::time::timeout(Duration::from_secs(5), frames.recv())
        .await
        .expect("a picture within 5 s")
        .unwrap();
    assert_eq!((first.picture.width, first.picture.height), (320, 240));
    assert_eq!(ask(&client, "takeoff"), "ok");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let before = rx.latest().unwrap();
    assert_eq!(ask(&client, "cw 90"), "ok");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let after = rx.latest().unwrap();
    assert!(after.seq > before.seq);
    let turned = mean_abs_diff(before.picture.gray(), after.picture.gray());
    assert!(turned > 15.0, "a quarter turn shows another wall: {turned}");
    let st = rx.stats();
    assert!(st.fps > 10.0 && st.fps < 20.0, "{st:?}");
    assert_eq!(st.frames_lost(), 0, "{st:?}");
    assert_eq!(ask(&client, "streamoff"), "ok");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let last = rx.latest().unwrap().seq;
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(rx.latest().unwrap().seq, last, "no video after streamoff");
    let _ = ask(&client, "land");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_simulated_anafi_serves_its_camera_over_rtsp_to_ffmpeg_and_to_us() {
    let mut sim = Command::new(env!("CARGO_BIN_EXE_airswarm"));
    sim.args([
        "sim",
        "--drones",
        "0",
        "--anafi",
        "1",
        "--bind",
        "127.0.86.1",
    ])
    .args(["--video", "320x240@15"]);
    let _sim = start_until(sim, "drone 1 listening");
    let url = "rtsp://127.0.86.1/live";
    // ffmpeg's own RTSP client, over UDP as the Anafi streams: ten whole pictures, as decoded
    // (yuv420p: the luma plane first).
    let out = Command::new("ffmpeg")
        .args(["-v", "error", "-rtsp_transport", "udp", "-i", url])
        .args([
            "-frames:v",
            "10",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "yuv420p",
            "-",
        ])
        .output()
        .expect("ffmpeg must be installed (scripts/deps)");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let size = 320 * 240;
    let picture = size * 3 / 2;
    assert_eq!(
        out.stdout.len(),
        10 * picture,
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let theirs = &out.stdout[9 * picture..9 * picture + size];
    let mean = theirs.iter().map(|v| *v as f64).sum::<f64>() / size as f64;
    assert!(
        mean > 20.0 && mean < 235.0,
        "a rendered room, not a blank picture: {mean}"
    );

    // Ours: the same stream through RTSP, RTP depacketizing and libavcodec.
    let rx = video::receiver::Receiver::start_rtsp(
        url,
        "127.0.86.100".parse().unwrap(),
        video::receiver::Decoding::Here,
    )
    .unwrap();
    let mut frames = rx.subscribe();
    let first = tokio::time::timeout(Duration::from_secs(8), frames.recv())
        .await
        .unwrap_or_else(|_| panic!("a picture within 8 s: {:?}", rx.stats()))
        .unwrap();
    assert_eq!((first.picture.width, first.picture.height), (320, 240));
    tokio::time::sleep(Duration::from_millis(500)).await;
    let ours = rx.latest().unwrap();
    // The drone stands still: both clients see the same picture (each session's encoder
    // starts afresh, so the pictures differ only by how far its rate control has settled).
    let same = mean_abs_diff(ours.picture.gray(), theirs);
    assert!(same < 3.0, "ffmpeg's picture and ours differ by {same}");

    // It follows the Anafi's true pose: flown by the driver, a turn shows another wall.
    let anafi = driver::Anafi::open(driver::AnafiConfig {
        id: "a1".into(),
        name: "a1".into(),
        address: "127.0.86.1".parse().unwrap(),
        bind: "127.0.86.100".parse().unwrap(),
    })
    .await
    .unwrap();
    let d: &dyn drone::Drone = &anafi;
    d.connect().await.unwrap();
    match d.start_video().await.unwrap() {
        drone::VideoSource::Rtsp { url: u } => assert_eq!(u, "rtsp://127.0.86.1:554/live"),
        other => panic!("{other:?}"),
    }
    d.takeoff().await.unwrap();
    let before = rx.latest().unwrap();
    d.set_velocity(&geometry::BodyVelocity {
        body_m_s: geometry::Vec3::new(0.0, 0.0, 0.0),
        yaw_rate_deg_s: 60.0,
    })
    .unwrap();
    tokio::time::sleep(Duration::from_millis(1500)).await;
    d.set_velocity(&geometry::BodyVelocity::HOVER).unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    let after = rx.latest().unwrap();
    let turned = mean_abs_diff(before.picture.gray(), after.picture.gray());
    assert!(turned > 15.0, "a turn shows another wall: {turned}");
    let st = rx.stats();
    assert!(st.fps > 10.0 && st.fps < 20.0, "{st:?}");
    assert_eq!(
        (st.frames_lost(), st.packets_lost, st.packets_malformed),
        (0, 0, 0),
        "{st:?}"
    );
    d.land().await.unwrap();
}

fn gray_png(path: &std::path::Path) -> Vec<u8> {
    let mut r = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(path).unwrap()))
        .read_info()
        .unwrap();
    let mut buf = vec![0u8; r.output_buffer_size()];
    let info = r.next_frame(&mut buf).unwrap();
    buf.truncate(info.buffer_size());
    buf
}

#[test]
fn a_stereo_sequence_is_written_as_a_euroc_folder_with_true_poses() {
    let out = common::scratch("stereo");
    let _ = std::fs::remove_dir_all(&out);
    let status = Command::new(env!("CARGO_BIN_EXE_airswarm"))
        .args([
            "video",
            "stereo",
            "--frames",
            "6",
            "--size",
            "320x240",
            "--baseline-m",
            "0.095",
            "--out",
        ])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let mav = out.join("mav0");
    for cam in ["cam0", "cam1"] {
        let csv = std::fs::read_to_string(mav.join(cam).join("data.csv")).unwrap();
        let rows: Vec<&str> = csv.lines().skip(1).collect();
        assert_eq!(rows.len(), 6);
        for r in &rows {
            let name = r.split(',').nth(1).unwrap();
            assert!(mav.join(cam).join("data").join(name).exists(), "{name}");
        }
    }
    let right = std::fs::read_to_string(mav.join("cam1/sensor.yaml")).unwrap();
    assert!(
        right.contains("resolution: [320, 240]") && right.contains("-0.095000"),
        "{right}"
    );
    let gt = std::fs::read_to_string(mav.join("state_groundtruth_estimate0/data.csv")).unwrap();
    assert_eq!(gt.lines().count(), 7);
    // The two cameras see the same wall 95 mm apart: alike, not equal.
    let first = std::fs::read_to_string(mav.join("cam0/data.csv"))
        .unwrap()
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .nth(1)
        .unwrap()
        .to_string();
    let (l, r) = (
        gray_png(&mav.join("cam0/data").join(&first)),
        gray_png(&mav.join("cam1/data").join(&first)),
    );
    assert_eq!(l.len(), 320 * 240);
    let d = mean_abs_diff(&l, &r);
    assert!(d > 1.0 && d < 60.0, "{d}");
    let _ = std::fs::remove_dir_all(&out);
}
