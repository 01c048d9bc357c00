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
    pub width: usize,
    pub height: usize,
    pub yuv420p: Vec<u8>,
    /// libavcodec concealed errors in it (missing or broken slices).
    pub damaged: bool,
}

impl Picture {
    /// The luma plane: the gray image.
    pub fn gray(&self) -> &[u8] {
        &self.yuv420p[..self.width * self.height]
    }

    /// The frame as packed RGB (BT.601, limited range, as the Tello encodes).
    pub fn to_rgb(&self) -> Vec<u8> {
        let (w, h) = (self.width, self.height);
        let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
        let (y, rest) = self.yuv420p.split_at(w * h);
        let (u, v) = rest.split_at(cw * ch);
        let mut out = Vec::with_capacity(w * h * 3);
        for r in 0..h {
            for c in 0..w {
                let yy = 1.164 * (y[r * w + c] as f32 - 16.0);
                let k = (r / 2) * cw + c / 2;
                let (uu, vv) = (u[k] as f32 - 128.0, v[k] as f32 - 128.0);
                let px = [yy + 1.596 * vv, yy - 0.392 * uu - 0.813 * vv, yy + 2.017 * uu];
                out.extend(px.iter().map(|p| p.round().clamp(0.0, 255.0) as u8));
            }
        }
        out
    }

    /// MD5 of the packed planes, hex: the last field of `ffmpeg -f framemd5 -pix_fmt yuv420p`.
    pub fn md5(&self) -> String {
        use md5::{Digest, Md5};
        Md5::digest(&self.yuv420p).iter().map(|b| format!("{b:02x}")).collect()
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    pub units: u64,
    pub pictures: u64,
    /// Access units dropped while waiting for SPS/PPS.
    pub skipped: u64,
    /// Access units libavcodec refused.
    pub failed: u64,
    /// Pictures libavcodec concealed errors in.
    pub damaged: u64,
}

pub struct Decoder {
    dec: ffmpeg::decoder::Video,
    frame: ffmpeg::frame::Video,
    waiting_for_key: bool,
    pub stats: DecodeStats,
}

impl Decoder {
    pub fn new() -> Result<Decoder, VideoError> {
        ffmpeg::init().map_err(VideoError::Codec)?;
        // libavcodec would print every concealed macroblock; the counters say it instead.
        ffmpeg::util::log::set_level(ffmpeg::util::log::Level::Fatal);
        let codec = ffmpeg::decoder::find(ffmpeg::codec::Id::H264).ok_or(VideoError::NoH264)?;
        let dec = ffmpeg::codec::Context::new_with_codec(codec).decoder().video().map_err(VideoError::Codec)?;
        Ok(Decoder { dec, frame: ffmpeg::frame::Video::empty(), waiting_for_key: true, stats: DecodeStats::default() })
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
        if f.format() != ffmpeg::format::Pixel::YUV420P && f.format() != ffmpeg::format::Pixel::YUVJ420P {
            return None;
        }
        let (w, h) = (f.width() as usize, f.height() as usize);
        let mut yuv = Vec::with_capacity(w * h * 3 / 2);
        for (plane, pw, ph) in [(0, w, h), (1, w.div_ceil(2), h.div_ceil(2)), (2, w.div_ceil(2), h.div_ceil(2))] {
            let stride = f.stride(plane);
            let data = f.data(plane);
            for row in 0..ph {
                yuv.extend_from_slice(data.get(row * stride..row * stride + pw)?);
            }
        }
        // SAFETY: reading two plain fields of the AVFrame this decoder owns.
        let damaged = unsafe {
            let raw = f.as_ptr();
            (*raw).decode_error_flags != 0 || ((*raw).flags & ffmpeg::ffi::AV_FRAME_FLAG_CORRUPT) != 0
        };
        Some(Picture { width: w, height: h, yuv420p: yuv, damaged })
    }
}
