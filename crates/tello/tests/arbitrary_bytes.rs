//! Property tests: the parsers take arbitrary bytes and never panic; what parses writes back to
//! something that parses to the same value.

use airswarm_tello::{Command, Query, Reply, Sdk, State};
use proptest::prelude::*;

const KEYS: &[&str] = &[
    "mid", "x", "y", "z", "mpry", "pitch", "roll", "yaw", "vgx", "vgy", "vgz", "templ", "temph",
    "tof", "h", "bat", "baro", "time", "agx", "agy", "agz", "ok", "error", "forward", "go",
    "curve", "rc", "cw",
];

/// Byte strings built from protocol-looking pieces, so the parsers' deeper branches are reached.
fn protocolish() -> impl Strategy<Value = Vec<u8>> {
    let piece = prop_oneof![
        proptest::sample::select(KEYS).prop_map(|k| k.as_bytes().to_vec()),
        any::<i32>().prop_map(|i| i.to_string().into_bytes()),
        any::<f64>().prop_map(|f| format!("{f:.2}").into_bytes()),
        proptest::sample::select(
            &[":", ";", ",", " ", "\r\n", "-", ".", "?", "m", "~", "dm", "mm"][..]
        )
        .prop_map(|s| s.as_bytes().to_vec()),
        proptest::collection::vec(any::<u8>(), 0..4),
    ];
    proptest::collection::vec(piece, 0..48).prop_map(|v| v.concat())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4000, ..ProptestConfig::default() })]

    #[test]
    fn state_parser_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        let _ = State::parse(&bytes);
    }

    #[test]
    fn state_parser_survives_protocolish_input(bytes in protocolish()) {
        if let Ok(s) = State::parse(&bytes) {
            let again = State::parse(s.to_string().as_bytes()).expect("formatted state parses");
            prop_assert_eq!(again.to_string(), s.to_string());
        }
    }

    #[test]
    fn reply_parser_never_panics(bytes in prop_oneof![protocolish(), proptest::collection::vec(any::<u8>(), 0..64)]) {
        if let Ok(r) = Reply::parse(&bytes) {
            for q in Query::ALL {
                let _ = q.parse_value(&r);
            }
        }
    }

    #[test]
    fn command_parser_never_panics(bytes in prop_oneof![protocolish(), proptest::collection::vec(any::<u8>(), 0..64)]) {
        for sdk in [Sdk::V1_3, Sdk::V2_0, Sdk::V3_0] {
            if let Ok(c) = Command::parse(&bytes, sdk) {
                // Whatever the drone accepts, we encode to a string that decodes to the same
                // command.
                prop_assert_eq!(Command::parse(c.to_string().as_bytes(), sdk).ok(), Some(c));
            }
        }
    }
}
