//! The generated messages against the bytes ARSDK puts on the wire, the descriptor table, and
//! the generator itself (rerun on Parrot's XML from the parrot-olympe wheel in .venv).

use airswarm_anafi::ardrone3::{piloting, piloting_state};
use airswarm_anafi::common::common as common_cls;
use airswarm_anafi::message::{self, describe, Buffer, DecodeError, Kind, Value};
use airswarm_anafi::{Message, MessageId};

#[test]
fn commands_encode_as_arsdk_does() {
    // TakeOff: project 1 (ardrone3), class 0 (Piloting), command 1, no arguments.
    assert_eq!(piloting::TakeOff.encode(), [1, 0, 1, 0]);
    assert_eq!(piloting::TakeOff::BUFFER, Buffer::Ack);
    // PCMD: u8 flag, i8 roll, pitch, yaw, gaz, u32 timestamp, little-endian; sent without ack.
    let pcmd = piloting::Pcmd {
        flag: 1,
        roll: -10,
        pitch: 20,
        yaw: 0,
        gaz: -1,
        timestamp_and_seq_num: 0x0102_0304,
    };
    assert_eq!(
        pcmd.encode(),
        [1, 0, 2, 0, 1, 0xf6, 20, 0, 0xff, 4, 3, 2, 1]
    );
    assert_eq!(piloting::Pcmd::BUFFER, Buffer::NonAck);
    assert_eq!(piloting::Pcmd::decode(&pcmd.encode()), Ok(pcmd));
    // moveBy: four floats.
    let m = piloting::MoveBy {
        d_x: 1.0,
        d_y: 0.0,
        d_z: -0.5,
        d_psi: 0.0,
    };
    let bytes = m.encode();
    assert_eq!(&bytes[..4], [1, 0, 7, 0]);
    assert_eq!(&bytes[4..8], 1.0f32.to_le_bytes());
    assert_eq!(&bytes[12..16], (-0.5f32).to_le_bytes());
    // AllStates (common.Common.AllStates): Olympe sends it on connect.
    assert_eq!(common_cls::AllStates.encode(), [0, 4, 0, 0]);
}

#[test]
fn events_decode_with_their_enums_and_keep_unknown_values() {
    let hovering = piloting_state::FlyingStateChanged {
        state: piloting_state::FlyingStateChangedState::Hovering,
    };
    let bytes = hovering.encode();
    assert_eq!(bytes, [1, 4, 1, 0, 2, 0, 0, 0]);
    assert_eq!(piloting_state::FlyingStateChanged::KIND, Kind::Event);
    assert_eq!(
        piloting_state::FlyingStateChanged::decode(&bytes).unwrap(),
        hovering
    );
    // A state a newer firmware adds is read, not refused.
    let newer = [1, 4, 1, 0, 99, 0, 0, 0];
    assert_eq!(
        piloting_state::FlyingStateChanged::decode(&newer)
            .unwrap()
            .state,
        piloting_state::FlyingStateChangedState::Other(99)
    );
    // Another message, a short one, a truncated one: typed errors.
    assert!(matches!(
        piloting_state::FlyingStateChanged::decode(&piloting::TakeOff.encode()),
        Err(DecodeError::WrongMessage { .. })
    ));
    assert_eq!(
        piloting::TakeOff::decode(&[1, 0]),
        Err(DecodeError::Short(2))
    );
    assert!(matches!(
        piloting_state::FlyingStateChanged::decode(&bytes[..6]),
        Err(DecodeError::Truncated {
            arg: 0,
            need: 4,
            left: 2,
            ..
        })
    ));
}

#[test]
fn every_message_is_described_and_decodable_by_its_descriptor() {
    let all = airswarm_anafi::generated::MESSAGES;
    assert!(all.len() > 600, "{}", all.len());
    // Sorted and unique, so describe() can search it.
    assert!(all.windows(2).all(|w| w[0].id < w[1].id));
    let d = describe(MessageId::new(1, 0, 2)).unwrap();
    assert_eq!(d.name, "ardrone3.Piloting.PCMD");
    assert_eq!(
        d.args,
        ["flag", "roll", "pitch", "yaw", "gaz", "timestampAndSeqNum"]
    );
    let (desc, values) = message::decode_any(&piloting::MoveBy::default().encode()).unwrap();
    assert_eq!(desc.name, "ardrone3.Piloting.moveBy");
    assert_eq!(values, vec![Value::Float(0.0); 4]);
    assert_eq!(
        MessageId::new(1, 4, 1).to_string(),
        "ardrone3.PilotingState.FlyingStateChanged"
    );
    assert!(matches!(
        message::decode_any(&[250, 250, 1, 0]),
        Err(DecodeError::Unknown(_))
    ));
}

#[test]
fn the_generated_messages_are_this_generators_output() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let python = std::env::var("AIRSWARM_PEER_PYTHON")
        .unwrap_or_else(|_| root.join("../../.venv/bin/python").display().to_string());
    let out = std::process::Command::new(&python)
        .arg(root.join("codegen.py"))
        .output()
        .unwrap_or_else(|e| panic!("{python}: {e} (run scripts/test: it installs parrot-olympe)"));
    assert!(
        out.status.success(),
        "codegen.py failed (is parrot-olympe 8.5.0 in .venv?): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let checked_in = std::fs::read_to_string(root.join("src/generated.rs")).unwrap();
    assert!(
        String::from_utf8_lossy(&out.stdout) == checked_in,
        "src/generated.rs is not codegen.py's output: regenerate it"
    );
}

mod arbitrary_bytes {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn no_bytes_panic_the_decoders(bytes in proptest::collection::vec(any::<u8>(), 0..96)) {
            // A malformed frame ends the datagram; the frames before it are still read.
            for f in airswarm_anafi::frame::frames(&bytes).flatten() {
                let _ = message::decode_any(f.payload);
            }
            let _ = message::decode_any(&bytes);
            let _ = piloting_state::FlyingStateChanged::decode(&bytes);
            let _ = piloting::Pcmd::decode(&bytes);
        }

        #[test]
        fn a_known_id_with_any_arguments_never_panics(id in 0usize..700, args in proptest::collection::vec(any::<u8>(), 0..64)) {
            let all = airswarm_anafi::generated::MESSAGES;
            let d = &all[id % all.len()];
            let mut payload = vec![d.id.project, d.id.class];
            payload.extend_from_slice(&d.id.command.to_le_bytes());
            payload.extend_from_slice(&args);
            let _ = message::decode_any(&payload);
        }
    }
}
