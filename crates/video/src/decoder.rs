//! H.264 decoding with FFmpeg's libavcodec: access units in, yuv420p pictures out.
//!
//! A stream joined mid-way (no SPS/PPS yet) or broken by loss is not an error of the caller:
//! access units are skipped until parameter sets arrive, and every skip, refusal and damaged
//! (concealed) picture is counted.

use crate::annexb::AccessUnit;
use crate::VideoError;
use ffmpeg_next as ffmpeg;

/// One decoded picture, planes packed one after another without padding (Y, then U, then V),
/// as ffmpeg's `framemd5` hashes them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Picture {
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    /// Y (`width * height`), then U and V (each half the width and height, rounded up).
    pub yuv420p: Vec<u8>,
    /// libavcodec concealed errors in it (missing or broken slices).
    pub damaged: bool,
}

impl Picture {
    /// The luma plane: the gray image.
    pub fn gray(&self) -> &[u8] {
        &self.yuv420p[..self.width * self.height]
    }

    /// The frame as packed RGB (BT.601, limited range, as the Tello encodes), in 8-bit fixed
    /// point (coefficients x 256, within one level of the exact conversion): it runs on every
    /// picture a ROS viewer gets.
    pub fn to_rgb(&self) -> Vec<u8> {
        let (w, h) = (self.width, self.height);
        let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
        let (y, rest) = self.yuv420p.split_at(w * h);
        let (u, v) = rest.split_at(cw * ch);
        let mut out = vec![0u8; w * h * 3];
        let clamp = |x: i32| (x >> 8).clamp(0, 255) as u8;
        for (r, row) in out.chunks_exact_mut(w * 3).enumerate() {
            let (yr, ur, vr) = (
                &y[r * w..(r + 1) * w],
                &u[(r / 2) * cw..],
                &v[(r / 2) * cw..],
            );
            for (c, px) in row.chunks_exact_mut(3).enumerate() {
                let yy = 298 * (yr[c] as i32 - 16) + 128;
                let (uu, vv) = (ur[c / 2] as i32 - 128, vr[c / 2] as i32 - 128);
                px[0] = clamp(yy + 409 * vv);
                px[1] = clamp(yy - 100 * uu - 208 * vv);
                px[2] = clamp(yy + 516 * uu);
            }
        }
        out
    }

    /// MD5 of the packed planes, hex: the last field of `ffmpeg -f framemd5 -pix_fmt yuv420p`.
    pub fn md5(&self) -> String {
        use md5::{Digest, Md5};
        Md5::digest(&self.yuv420p)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::Picture;

    #[test]
    fn rgb_is_within_one_level_of_the_exact_bt601_conversion() {
        // Every Y level and a spread of U and V levels.
        let (w, h) = (64, 64);
        let mut yuv = Vec::new();
        yuv.extend((0..w * h).map(|i| (i % 256) as u8));
        yuv.extend((0..(w / 2) * (h / 2)).map(|i| (i * 7 % 256) as u8));
        yuv.extend((0..(w / 2) * (h / 2)).map(|i| (i * 13 % 256) as u8));
        let p = Picture {
            width: w,
            height: h,
            yuv420p: yuv.clone(),
            damaged: false,
        };
        let rgb = p.to_rgb();
        for r in 0..h {
            for c in 0..w {
                let k = (r / 2) * (w / 2) + c / 2;
                let (y, u, v) = (
                    yuv[r * w + c] as f32 - 16.0,
                    yuv[w * h + k] as f32 - 128.0,
                    yuv[w * h + w * h / 4 + k] as f32 - 128.0,
                );
                let exact = [
                    1.164 * y + 1.596 * v,
                    1.164 * y - 0.392 * u - 0.813 * v,
                    1.164 * y + 2.017 * u,
                ];
                for ch in 0..3 {
                    let want = exact[ch].round().clamp(0.0, 255.0);
                    let got = rgb[(r * w + c) * 3 + ch] as f32;
                    assert!(
                        (got - want).abs() <= 1.0,
                        "({r},{c}) channel {ch}: {got} vs {want}"
                    );
                }
            }
        }
    }
}

/// A decoder's counters since it was made.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// Access units given to [`Decoder::decode`].
    pub units: u64,
    /// Pictures that came out.
    pub pictures: u64,
    /// Access units dropped while waiting for SPS/PPS.
    pub skipped: u64,
    /// Access units libavcodec refused.
    pub failed: u64,
    /// Pictures libavcodec concealed errors in.
    pub damaged: u64,
}

/// An H.264 decoder (libavcodec) that waits for parameter sets and counts what it drops.
pub struct Decoder {
    dec: ffmpeg::decoder::Video,
    frame: ffmpeg::frame::Video,
    waiting_for_key: bool,
    /// What it has decoded, skipped and refused so far.
    pub stats: DecodeStats,
}

impl Decoder {
    /// A decoder waiting for its first SPS/PPS; libavcodec's own logging is silenced.
    pub fn new() -> Result<Decoder, VideoError> {
        ffmpeg::init().map_err(VideoError::Codec)?;
        // libavcodec would print every concealed macroblock; the counters say it instead.
        ffmpeg::util::log::set_level(ffmpeg::util::log::Level::Fatal);
        let codec = ffmpeg::decoder::find(ffmpeg::codec::Id::H264).ok_or(VideoError::NoH264)?;
        let dec = ffmpeg::codec::Context::new_with_codec(codec)
            .decoder()
            .video()
            .map_err(VideoError::Codec)?;
        Ok(Decoder {
            dec,
            frame: ffmpeg::frame::Video::empty(),
            waiting_for_key: true,
            stats: DecodeStats::default(),
        })
    }

    /// Decodes one access unit; returns the pictures it completed (none while waiting for a
    /// keyframe, or when the unit was refused).
    pub fn decode(&mut self, au: &AccessUnit) -> Vec<Picture> {
        self.stats.units += 1;
        // Nothing decodes before the parameter sets; from them on libavcodec decides (it
        // conceals what references a missing picture, as ffmpeg does).
        if self.waiting_for_key {
            if !au.has_parameter_sets {
                self.stats.skipped += 1;
                return Vec::new();
            }
            self.waiting_for_key = false;
        }
        let packet = ffmpeg::Packet::copy(&au.bytes);
        if self.dec.send_packet(&packet).is_err() {
            self.stats.failed += 1;
            return Vec::new();
        }
        self.receive()
    }

    /// Drains the pictures the decoder still holds (end of stream).
    pub fn finish(&mut self) -> Vec<Picture> {
        if self.dec.send_eof().is_err() {
            return Vec::new();
        }
        self.receive()
    }

    fn receive(&mut self) -> Vec<Picture> {
        let mut out = Vec::new();
        while self.dec.receive_frame(&mut self.frame).is_ok() {
            if let Some(p) = self.picture() {
                self.stats.pictures += 1;
                self.stats.damaged += u64::from(p.damaged);
                out.push(p);
            }
        }
        out
    }

    /// The current frame, packed as yuv420p (the Tello's format; other formats are not
    /// converted and are dropped).
    fn picture(&self) -> Option<Picture> {
        let f = &self.frame;
        if f.format() != ffmpeg::format::Pixel::YUV420P
            && f.format() != ffmpeg::format::Pixel::YUVJ420P
        {
            return None;
        }
        let (w, h) = (f.width() as usize, f.height() as usize);
        let mut yuv = Vec::with_capacity(w * h * 3 / 2);
        for (plane, pw, ph) in [
            (0, w, h),
            (1, w.div_ceil(2), h.div_ceil(2)),
            (2, w.div_ceil(2), h.div_ceil(2)),
        ] {
            let stride = f.stride(plane);
            let data = f.data(plane);
            for row in 0..ph {
                yuv.extend_from_slice(data.get(row * stride..row * stride + pw)?);
            }
        }
        // SAFETY: reading two plain fields of the AVFrame this decoder owns.
        #[allow(unsafe_code)]
        let damaged = unsafe {
            let raw = f.as_ptr();
            (*raw).decode_error_flags != 0
                || ((*raw).flags & ffmpeg::ffi::AV_FRAME_FLAG_CORRUPT) != 0
        };
        Some(Picture {
            width: w,
            height: h,
            yuv420p: yuv,
            damaged,
        })
    }
}
