//! The simulated camera: after `streamon` a simulated drone streams rendered H.264 to the
//! client's video port as a Tello does, and what it shows follows its true pose.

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
    let out = std::env::temp_dir().join(format!("airswarm-stereo-{}", std::process::id()));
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
