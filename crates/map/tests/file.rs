//! A map survives the file round trip bit for bit, and every kind of damage is refused by name.

use airswarm_map::build::{BuildOptions, MapBuilder};
use airswarm_map::file::{self, MapFileError};
use camera::Camera;
use geometry::rigid::Pose3;
use nalgebra::Vector3;
use vision::Gray;

fn textured(width: usize, height: usize, seed: u32) -> Vec<u8> {
    let mut state = seed;
    let cells: Vec<u8> = (0..(width / 6 + 1) * (height / 6 + 1))
        .map(|_| {
            state = state.wrapping_mul(1664525).wrapping_add(1013904223);
            (state >> 24) as u8
        })
        .collect();
    (0..width * height)
        .map(|i| cells[(i / width / 6) * (width / 6 + 1) + (i % width) / 6])
        .collect()
}

fn small_map() -> airswarm_map::Map {
    let camera = Camera {
        name: "test".into(),
        width: 320,
        height: 240,
        fx: 300.0,
        fy: 300.0,
        cx: 160.0,
        cy: 120.0,
        distortion: [0.0; 5],
    };
    let mut b = MapBuilder::new(BuildOptions::default(), "synthetic").unwrap();
    let depth = vec![10000u16; 320 * 240]; // a wall 2 m away
    for k in 0..3 {
        let img = textured(320, 240, 7 + k);
        let pose = Pose3 {
            rotation: nalgebra::Matrix3::identity(),
            translation_m: Vector3::new(0.05 * k as f64, 0.0, 0.0),
        };
        let r = b
            .add_rgbd(
                &camera,
                k as f64,
                k,
                Gray {
                    width: 320,
                    height: 240,
                    data: &img,
                },
                &depth,
                5000.0,
                &pose,
            )
            .unwrap();
        assert!(r.points > 100, "{r:?}");
    }
    b.finish(None).unwrap()
}

#[test]
fn round_trip_and_damage() {
    let map = small_map();
    assert_eq!(map.keyframes.len(), 3);
    assert!(!map.landmarks.is_empty() && map.vocabulary.words() > 10);
    let bytes = file::to_bytes(&map).unwrap();
    let back = file::from_bytes(&bytes).unwrap();
    assert_eq!(
        file::to_bytes(&back).unwrap(),
        bytes,
        "the round trip changed the map"
    );

    let dir = std::env::temp_dir().join(format!("airswarm-map-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.map");
    file::save(&map, &path).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
    assert!(!path.with_extension("tmp").exists());

    assert!(matches!(
        file::from_bytes(b"AIRSW"),
        Err(MapFileError::NotAMap)
    ));
    let mut v = bytes.clone();
    // A version 1 file (before keyframes kept their depths) is refused by name.
    v[8] = 1;
    assert!(matches!(
        file::from_bytes(&v),
        Err(MapFileError::Version { found: 1 })
    ));
    assert!(matches!(
        file::from_bytes(&bytes[..bytes.len() - 1]),
        Err(MapFileError::Truncated { .. })
    ));
    // Every single-bit flip in the payload is caught (sampled across it).
    for at in (24..bytes.len()).step_by(bytes.len() / 97 + 1) {
        let mut d = bytes.clone();
        d[at] ^= 1;
        assert!(
            matches!(file::from_bytes(&d), Err(MapFileError::Checksum { .. })),
            "flip at {at}"
        );
    }
    // A payload that passes the checksum but points nowhere is refused too.
    let mut broken = map.clone();
    broken.keyframes[0].landmarks[0] = broken.landmarks.len() as u32 + 5;
    let e = file::from_bytes(&file::to_bytes(&broken).unwrap()).unwrap_err();
    assert!(matches!(e, MapFileError::Invalid(_)), "{e}");
    let mut broken = map.clone();
    broken.inverted_index.pop();
    assert!(matches!(
        file::from_bytes(&file::to_bytes(&broken).unwrap()),
        Err(MapFileError::Invalid(_))
    ));
    let _ = std::fs::remove_dir_all(&dir);
}
