//! The real Tello clip against FFmpeg's own command line (Debian's `ffmpeg`, the peer): the same
//! pictures, bit for bit, from the file and from its 1082 datagrams replayed over loopback UDP
//! with their boundaries; the short clips; the fragment without SPS/PPS; and arbitrary bytes.

use airswarm_video::receiver::Receiver;
use airswarm_video::{source, Assembler, Decoder};
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn data(name: &str) -> PathBuf {
    testdata::shared("tello-video").join(name)
}

/// `ffmpeg -i FILE -f framemd5 -pix_fmt yuv420p -`: the hash of every picture.
fn ffmpeg_md5s(file: &Path) -> Vec<String> {
    let out = Command::new("ffmpeg")
        .args(["-v", "error", "-i"])
        .arg(file)
        .args(["-f", "framemd5", "-pix_fmt", "yuv420p", "-"])
        .output()
        .expect("Debian's ffmpeg must be installed (scripts/test installs it)");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .filter_map(|l| l.rsplit(',').next().map(|h| h.trim().to_string()))
        .collect()
}

/// Our hashes, feeding `chunks` through the assembler and libavcodec as `video decode` does.
fn our_md5s(chunks: &[Vec<u8>], datagrams: bool) -> (Vec<String>, airswarm_video::DecodeStats) {
    let d = source::decode_all(chunks, datagrams).unwrap();
    (d.pictures.iter().map(|p| p.md5()).collect(), d.stats)
}

#[test]
fn the_real_clip_decodes_to_ffmpegs_pictures_from_the_file_and_from_its_datagrams() {
    let want = ffmpeg_md5s(&data("test.h264"));
    assert_eq!(want.len(), 68);
    let (file, stats) = our_md5s(&[source::read_file(&data("test.h264")).unwrap()], false);
    assert_eq!(file, want);
    assert_eq!((stats.failed, stats.damaged), (0, 0));
    let dgrams = source::read_datagrams(&data("test_udp_payloads.lenprefixed.bin")).unwrap();
    assert_eq!(dgrams.len(), 1082);
    let (from_datagrams, stats) = our_md5s(&dgrams, true);
    assert_eq!(from_datagrams, want);
    assert_eq!((stats.failed, stats.damaged, stats.skipped), (0, 0, 0));
}

#[test]
fn every_short_clip_matches_ffmpeg() {
    let mut clips: Vec<PathBuf> = std::fs::read_dir(data("short-clips"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    clips.sort();
    assert_eq!(clips.len(), 7);
    for clip in clips {
        let want = ffmpeg_md5s(&clip);
        assert!(!want.is_empty(), "{}", clip.display());
        let (got, _) = our_md5s(&[source::read_file(&clip).unwrap()], false);
        assert_eq!(got, want, "{}", clip.display());
    }
}

#[test]
fn a_fragment_without_parameter_sets_is_skipped_and_counted() {
    let (got, stats) = our_md5s(&[source::read_file(&data("file.h264")).unwrap()], false);
    assert!(got.is_empty());
    assert!(stats.skipped > 50, "{stats:?}");
    assert_eq!(stats.pictures, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_datagrams_replayed_over_udp_arrive_as_ffmpegs_pictures_with_arrival_times() {
    let want = ffmpeg_md5s(&data("test.h264"));
    let rx = Receiver::start("127.0.81.1:0".parse().unwrap())
        .await
        .unwrap();
    let mut frames = rx.subscribe();
    let dgrams = source::read_datagrams(&data("test_udp_payloads.lenprefixed.bin")).unwrap();
    let to = rx.addr;
    // Sent as the drone would: datagram by datagram, a frame's worth then a pause (30 fps).
    let sender = std::thread::spawn(move || {
        let s = std::net::UdpSocket::bind("127.0.81.2:0").unwrap();
        for d in dgrams {
            s.send_to(&d, to).unwrap();
            std::thread::sleep(Duration::from_micros(if d.len() < 1458 {
                30_000
            } else {
                300
            }));
        }
    });
    let mut got = Vec::new();
    let mut last_arrival = None;
    while got.len() < want.len() {
        let f = tokio::time::timeout(Duration::from_secs(10), frames.recv())
            .await
            .expect("a picture within 10 s")
            .unwrap();
        assert_eq!(f.seq as usize, got.len() + 1);
        assert!(f.arrival <= f.decoded);
        if let Some(prev) = last_arrival {
            assert!(f.arrival >= prev, "arrival times run forward");
        }
        last_arrival = Some(f.arrival);
        got.push(f.picture.md5());
    }
    sender.join().unwrap();
    assert_eq!(got, want);
    let st = rx.stats();
    assert_eq!(
        (
            st.datagrams,
            st.frames,
            st.queue_drops,
            st.failed,
            st.damaged
        ),
        (1082, 68, 0, 0, 0),
        "{st:?}"
    );
    // The replay paces itself with sleeps; a loaded machine oversleeps, so only a sane rate is
    // asked.
    assert!(st.fps > 5.0 && st.bitrate_kbit_s > 100.0, "{st:?}");
    assert_eq!(rx.latest().map(|f| f.seq), Some(68));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]
    /// Arbitrary datagrams, some starting like H.264, never crash the assembler or the decoder.
    #[test]
    fn arbitrary_datagrams_never_crash(dgrams in proptest::collection::vec(
        prop_oneof![
            proptest::collection::vec(any::<u8>(), 0..1500),
            proptest::collection::vec(any::<u8>(), 0..300).prop_map(|mut v| { v.splice(0..0, [0, 0, 0, 1, 0x67]); v }),
            proptest::collection::vec(any::<u8>(), 0..300).prop_map(|mut v| { v.splice(0..0, [0, 0, 1, 0x65, 0x88]); v }),
        ], 0..40)) {
        let mut asm = Assembler::new();
        let mut dec = Decoder::new().unwrap();
        for d in &dgrams {
            for au in asm.push_datagram(d) {
                let _ = dec.decode(&au);
            }
        }
        let _ = dec.finish();
    }
}
