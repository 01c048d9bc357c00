//! Video thumbnails for the table: the newest picture, gray, 160 pixels wide, as a PNG data
//! URL, made at most twice a second per drone.

use crate::{lock, AppState};
use std::time::{Duration, Instant};

const WIDTH: usize = 160;

pub(crate) fn latest(s: &AppState, id: &str) -> Option<String> {
    let (_, rx) = s.video.iter().find(|(v, _)| v == id)?;
    let frame = rx.latest()?;
    let mut cache = lock(&s.thumbnails);
    if let Some((seq, made, url)) = cache.get(id) {
        if *seq == frame.seq || made.elapsed() < Duration::from_millis(500) {
            return Some(url.clone());
        }
    }
    let p = &frame.picture;
    let url = encode(p.gray(), p.width, p.height)?;
    cache.insert(id.to_string(), (frame.seq, Instant::now(), url.clone()));
    Some(url)
}

/// Box-filters `gray` down to 160 pixels wide and encodes it.
fn encode(gray: &[u8], w: usize, h: usize) -> Option<String> {
    let k = (w / WIDTH).max(1);
    let (tw, th) = (w / k, h / k);
    if tw == 0 || th == 0 || gray.len() < w * h {
        return None;
    }
    let mut small = Vec::with_capacity(tw * th);
    for y in 0..th {
        for x in 0..tw {
            let mut sum = 0u32;
            for dy in 0..k {
                let row = (y * k + dy) * w + x * k;
                sum += gray[row..row + k].iter().map(|v| *v as u32).sum::<u32>();
            }
            small.push((sum / (k * k) as u32) as u8);
        }
    }
    let mut png_bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut png_bytes, tw as u32, th as u32);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut wr = enc.write_header().ok()?;
        wr.write_image_data(&small).ok()?;
    }
    Some(format!("data:image/png;base64,{}", base64(&png_bytes)))
}

fn base64(data: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(data.len().div_ceil(3) * 4);
    for c in data.chunks(3) {
        let b = [c[0], *c.get(1).unwrap_or(&0), *c.get(2).unwrap_or(&0)];
        let n = (b[0] as u32) << 16 | (b[1] as u32) << 8 | b[2] as u32;
        for (i, shift) in [18, 12, 6, 0].into_iter().enumerate() {
            out.push(if i <= c.len() {
                T[((n >> shift) & 63) as usize] as char
            } else {
                '='
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_the_rfc_examples() {
        for (raw, enc) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(raw.as_bytes()), enc);
        }
    }

    #[test]
    fn a_thumbnail_is_a_png_of_the_downscaled_picture() {
        let gray: Vec<u8> = (0..960 * 720).map(|i| (i % 960 / 4) as u8).collect();
        let url = encode(&gray, 960, 720).unwrap();
        assert!(
            url.starts_with("data:image/png;base64,iVBORw0KGgo"),
            "{}",
            &url[..40]
        );
    }
}
