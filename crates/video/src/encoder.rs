//! H.264 encoding with libx264 through libavcodec, as a Tello camera does: yuv420p pictures in,
//! Annex-B access units out (SPS and PPS before every IDR, no B-frames, low latency), cut into
//! datagrams of at most 1460 bytes.

use crate::decoder::Picture;
use crate::VideoError;
use ffmpeg_next as ffmpeg;

/// The Tello's largest video datagram.
pub const DATAGRAM: usize = 1460;

/// An H.264 encoder (libx264) set up as a Tello camera's.
pub struct Encoder {
    enc: ffmpeg::encoder::Video,
    frame: ffmpeg::frame::Video,
    packet: ffmpeg::Packet,
    next_pts: i64,
    /// Picture width it takes (pixels).
    pub width: usize,
    /// Picture height it takes (pixels).
    pub height: usize,
}

impl Encoder {
    /// `fps` frames a second, a keyframe every `gop` frames, about `bitrate` bits a second.
    pub fn new(
        width: usize,
        height: usize,
        fps: u32,
        gop: u32,
        bitrate: usize,
    ) -> Result<Encoder, VideoError> {
        ffmpeg::init().map_err(VideoError::Codec)?;
        ffmpeg::util::log::set_level(ffmpeg::util::log::Level::Fatal);
        let codec = ffmpeg::encoder::find_by_name("libx264").ok_or(VideoError::NoH264)?;
        let mut ctx = ffmpeg::codec::Context::new_with_codec(codec)
            .encoder()
            .video()
            .map_err(VideoError::Codec)?;
        ctx.set_width(width as u32);
        ctx.set_height(height as u32);
        ctx.set_format(ffmpeg::format::Pixel::YUV420P);
        ctx.set_time_base((1, fps.max(1) as i32));
        ctx.set_frame_rate(Some((fps.max(1) as i32, 1)));
        ctx.set_gop(gop.max(1));
        ctx.set_max_b_frames(0);
        ctx.set_bit_rate(bitrate);
        let mut opts = ffmpeg::Dictionary::new();
        opts.set("preset", "ultrafast");
        opts.set("tune", "zerolatency");
        opts.set("profile", "main");
        let enc = ctx.open_with(opts).map_err(VideoError::Codec)?;
        let frame =
            ffmpeg::frame::Video::new(ffmpeg::format::Pixel::YUV420P, width as u32, height as u32);
        Ok(Encoder {
            enc,
            frame,
            packet: ffmpeg::Packet::empty(),
            next_pts: 0,
            width,
            height,
        })
    }

    /// Encodes one picture of this encoder's size; returns the access units that came out.
    pub fn encode(&mut self, p: &Picture) -> Result<Vec<Vec<u8>>, VideoError> {
        let (w, h) = (self.width, self.height);
        let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
        if p.width != w || p.height != h || p.yuv420p.len() < w * h + 2 * cw * ch {
            return Err(VideoError::Size {
                want: (w, h),
                got: (p.width, p.height),
            });
        }
        let mut offset = 0;
        for (plane, pw, ph) in [(0, w, h), (1, cw, ch), (2, cw, ch)] {
            let stride = self.frame.stride(plane);
            let data = self.frame.data_mut(plane);
            for row in 0..ph {
                data[row * stride..row * stride + pw]
                    .copy_from_slice(&p.yuv420p[offset + row * pw..offset + (row + 1) * pw]);
            }
            offset += pw * ph;
        }
        self.frame.set_pts(Some(self.next_pts));
        self.next_pts += 1;
        self.enc
            .send_frame(&self.frame)
            .map_err(VideoError::Codec)?;
        let mut out = Vec::new();
        while self.enc.receive_packet(&mut self.packet).is_ok() {
            if let Some(d) = self.packet.data() {
                out.push(d.to_vec());
            }
        }
        Ok(out)
    }
}

/// Cuts an access unit into datagrams as the drone does: full ones of 1460 bytes, then the rest.
pub fn datagrams(au: &[u8]) -> impl Iterator<Item = &[u8]> {
    au.chunks(DATAGRAM)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::annexb::{nal_units, Assembler, NAL_IDR, NAL_PPS, NAL_SPS};
    use crate::decoder::Decoder;

    fn gradient(w: usize, h: usize, shift: usize) -> Picture {
        let mut yuv = Vec::with_capacity(w * h * 3 / 2);
        for y in 0..h {
            for x in 0..w {
                yuv.push(((x + shift) * 255 / w) as u8 ^ ((y / 8) as u8 & 0x10));
            }
        }
        yuv.extend(std::iter::repeat_n(
            128u8,
            w.div_ceil(2) * h.div_ceil(2) * 2,
        ));
        Picture {
            width: w,
            height: h,
            yuv420p: yuv,
            damaged: false,
        }
    }

    #[test]
    fn encoded_pictures_come_back_through_datagrams_and_the_decoder() {
        let (w, h) = (320, 240);
        let mut enc = Encoder::new(w, h, 30, 10, 1_000_000).unwrap();
        let mut asm = Assembler::new();
        let mut dec = Decoder::new().unwrap();
        let (mut sent, mut got, mut idrs_with_headers) = (Vec::new(), Vec::new(), 0);
        for k in 0..25 {
            let p = gradient(w, h, 4 * k);
            for au in enc.encode(&p).unwrap() {
                let types: Vec<u8> = nal_units(&au).iter().map(|n| n[0] & 0x1f).collect();
                if types.contains(&NAL_IDR) {
                    assert!(
                        types.contains(&NAL_SPS) && types.contains(&NAL_PPS),
                        "{types:?}"
                    );
                    idrs_with_headers += 1;
                }
                for d in datagrams(&au) {
                    assert!(d.len() <= DATAGRAM);
                    for unit in asm.push_datagram(d) {
                        got.extend(dec.decode(&unit));
                    }
                }
            }
            sent.push(p);
        }
        got.extend(asm.flush().map(|u| dec.decode(&u)).unwrap_or_default());
        got.extend(dec.finish());
        assert_eq!(got.len(), sent.len());
        assert!(
            idrs_with_headers >= 3,
            "a keyframe every 10 frames, each with SPS and PPS"
        );
        for (a, b) in sent.iter().zip(&got) {
            let mad: f64 = a
                .gray()
                .iter()
                .zip(b.gray())
                .map(|(x, y)| (*x as f64 - *y as f64).abs())
                .sum::<f64>()
                / (w * h) as f64;
            assert!(mad < 6.0, "mean absolute luma error {mad}");
        }
    }
}
