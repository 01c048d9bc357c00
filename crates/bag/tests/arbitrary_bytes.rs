//! The CDR reader and the pixel decoders on arbitrary bytes, and on real messages cut short or
//! with bytes changed: an error or a value, never a panic or an allocation the message does
//! not pay for.

use airswarm_bag::{cdr, pixels};
use proptest::prelude::*;

/// A valid mono8 Image message (little-endian CDR), as a driver writes it.
fn image_message(w: u32, h: u32) -> Vec<u8> {
    let mut m = vec![0, 1, 0, 0];
    let pad = |m: &mut Vec<u8>, n: usize| {
        while !(m.len() - 4).is_multiple_of(n) {
            m.push(0);
        }
    };
    let u32le = |m: &mut Vec<u8>, v: u32| {
        pad(m, 4);
        m.extend(v.to_le_bytes());
    };
    u32le(&mut m, 12);
    u32le(&mut m, 5);
    u32le(&mut m, 4);
    m.extend(b"cam\0");
    u32le(&mut m, h);
    u32le(&mut m, w);
    u32le(&mut m, 6);
    m.extend(b"mono8\0");
    m.push(0);
    u32le(&mut m, w);
    u32le(&mut m, w * h);
    m.extend((0..w * h).map(|i| i as u8));
    m
}

fn every_decoder(bytes: &[u8]) {
    if let Ok(i) = cdr::image(bytes) {
        let _ = pixels::gray(&i);
        let _ = pixels::depth(&i);
    }
    if let Ok(c) = cdr::compressed_image(bytes) {
        let _ = pixels::compressed_gray(&c);
        let _ = pixels::compressed_depth(&c);
    }
    let _ = cdr::camera_info(bytes);
    let _ = cdr::imu(bytes);
    let _ = cdr::tf_message(bytes);
}

proptest! {
    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        every_decoder(&bytes);
        let mut framed = vec![0, 1, 0, 0];
        framed.extend(&bytes);
        every_decoder(&framed);
    }

    #[test]
    fn real_messages_cut_or_changed_never_panic(
        w in 1u32..40, h in 1u32..30, cut in 0usize..2000, at in 0usize..2000, to in any::<u8>()
    ) {
        let mut m = image_message(w, h);
        let good = cdr::image(&m).map(|i| pixels::gray(&i).map(|g| g.data.len()));
        prop_assert_eq!(good, Ok(Ok((w * h) as usize)));
        let n = m.len();
        m[at % n] = to;
        every_decoder(&m);
        every_decoder(&m[..cut % n]);
    }
}
