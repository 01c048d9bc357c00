//! A simulated drone's camera: while the drone streams, pictures of the textured room at its
//! true pose, encoded with libx264 and sent as the Tello sends them (SPS and PPS before each
//! IDR, datagrams of at most 1460 bytes, from the drone's address to the client's video port).
//! Each camera runs on its own thread so rendering never delays the protocol.

use crate::model::Truth;
use scene::{Rays, Scene};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// Resolution and rate of the simulated stream (the Tello's is 960x720 at 30 fps).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VideoOptions {
    pub width: u32,
    pub height: u32,
    pub fps: u32,
    /// Paint each picture's capture time into its top-left corner (see [`read_stamp`]), for
    /// end-to-end latency measurements.
    pub stamp: bool,
}

impl Default for VideoOptions {
    fn default() -> Self {
        VideoOptions {
            width: 960,
            height: 720,
            fps: 30,
            stamp: false,
        }
    }
}

/// The stamp: 16 bits of milliseconds (modulo 65536) as 16 black or white 16x16 squares in the
/// top row, big enough to survive H.264 compression.
const STAMP_BITS: usize = 16;
const STAMP_BLOCK: usize = 16;

fn paint_stamp(yuv: &mut [u8], width: usize, ms: u16) {
    for bit in 0..STAMP_BITS {
        let on = (ms >> bit) & 1 == 1;
        for r in 0..STAMP_BLOCK {
            let row = r * width + bit * STAMP_BLOCK;
            if let Some(px) = yuv.get_mut(row..row + STAMP_BLOCK) {
                px.fill(if on { 235 } else { 16 });
            }
        }
    }
}

/// The milliseconds a stamped picture was captured at (modulo 65536), from its gray plane.
pub fn read_stamp(gray: &[u8], width: usize) -> Option<u16> {
    if width < STAMP_BITS * STAMP_BLOCK || gray.len() < width * STAMP_BLOCK {
        return None;
    }
    let mut ms = 0u16;
    for bit in 0..STAMP_BITS {
        // The middle of the square: its edges blur in compression.
        let mut sum = 0u32;
        for r in 4..12 {
            let row = r * width + bit * STAMP_BLOCK + 4;
            sum += gray[row..row + 8].iter().map(|v| *v as u32).sum::<u32>();
        }
        if sum / 64 > 125 {
            ms |= 1 << bit;
        }
    }
    Some(ms)
}

/// What every camera of a fleet shares: the room and the rays of one resolution.
pub struct Optics {
    pub scene: Scene,
    pub rays: Rays,
    pub opts: VideoOptions,
}

impl Optics {
    /// The room of photographs (`scene::texture_dir`) seen by the Tello's camera at `opts`.
    pub fn room(opts: VideoOptions) -> Result<Optics, String> {
        let scene = Scene::room(&scene::texture_dir()).map_err(|e| e.to_string())?;
        let rays = Rays::new(::camera::Camera::tello().scaled(opts.width, opts.height));
        Ok(Optics { scene, rays, opts })
    }
}

/// One drone's camera: streams while the drone is streaming, to its client's video port.
pub struct Follower {
    optics: Arc<Optics>,
    truth: watch::Receiver<Truth>,
    bind: SocketAddr,
    epoch: Instant,
    stream: Option<Stream>,
    failed: Option<SocketAddr>,
}

impl Follower {
    pub fn new(
        optics: Arc<Optics>,
        truth: watch::Receiver<Truth>,
        bind: SocketAddr,
        epoch: tokio::time::Instant,
    ) -> Follower {
        Follower {
            optics,
            truth,
            bind,
            epoch: epoch.into_std(),
            stream: None,
            failed: None,
        }
    }

    /// Starts, moves or stops the stream to match `streamon`/`streamoff` and the video port.
    pub fn follow(&mut self, model: &crate::DroneModel) {
        let want = if model.is_streaming() {
            model.video_destination()
        } else {
            None
        };
        if self.stream.as_ref().map(|s| s.destination) != want
            && (want.is_none() || self.failed != want)
        {
            self.stream = want.and_then(|to| {
                Stream::start(
                    self.optics.clone(),
                    self.truth.clone(),
                    self.bind,
                    to,
                    self.epoch,
                )
            });
            if let (Some(to), None) = (want, &self.stream) {
                // Said once per destination, not retried every tick.
                eprintln!(
                    "simulated camera: cannot stream to {to} (no libx264 encoder, or no socket on {})",
                    self.bind
                );
                self.failed = want;
            }
        }
    }
}

/// Where a camera's access units go, with their capture time since the fleet's epoch.
pub type Sink = Box<dyn FnMut(&[u8], Duration) + Send>;

/// A running camera; dropping it stops the stream.
pub struct Stream {
    stop: Arc<AtomicBool>,
    pub destination: SocketAddr,
}

impl Drop for Stream {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

impl Stream {
    /// Starts sending to `destination` from `bind` (the drone's address, any port), as the
    /// Tello does. Stamps count milliseconds from `epoch`.
    pub fn start(
        optics: Arc<Optics>,
        truth: watch::Receiver<Truth>,
        bind: SocketAddr,
        destination: SocketAddr,
        epoch: Instant,
    ) -> Option<Stream> {
        let socket = std::net::UdpSocket::bind(bind).ok()?;
        let send = move |au: &[u8], _: Duration| {
            for d in video::encoder::datagrams(au) {
                // A lost datagram is the Wi-Fi's loss, as on the real drone.
                let _ = socket.send_to(d, destination);
            }
        };
        Stream::start_with(optics, truth, destination, epoch, Box::new(send))
    }

    /// Renders and encodes at the stream's rate on a thread of its own, handing each access
    /// unit to `send` with its capture time since `epoch`.
    pub fn start_with(
        optics: Arc<Optics>,
        truth: watch::Receiver<Truth>,
        destination: SocketAddr,
        epoch: Instant,
        mut send: Sink,
    ) -> Option<Stream> {
        let o = optics.opts;
        let mut enc = video::encoder::Encoder::new(
            o.width as usize,
            o.height as usize,
            o.fps,
            o.fps,
            1_000_000 * (o.width as usize * o.height as usize) / (960 * 720) + 200_000,
        )
        .ok()?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        std::thread::Builder::new()
            .name("sim camera".into())
            .spawn(move || {
                let period = Duration::from_secs_f64(1.0 / o.fps.max(1) as f64);
                let mut next = Instant::now();
                while !flag.load(Ordering::Relaxed) {
                    let pose = truth.borrow().pose();
                    let captured = epoch.elapsed();
                    let (w, h, mut yuv) = optics.scene.render(&optics.rays, &pose);
                    if o.stamp {
                        paint_stamp(&mut yuv, w, (captured.as_millis() % 65536) as u16);
                    }
                    let p = video::Picture {
                        width: w,
                        height: h,
                        yuv420p: yuv,
                        damaged: false,
                    };
                    if let Ok(units) = enc.encode(&p) {
                        for au in units {
                            send(&au, captured);
                        }
                    }
                    next += period;
                    match next.checked_duration_since(Instant::now()) {
                        Some(wait) => std::thread::sleep(wait),
                        // Behind (a slow machine): skip ahead rather than burst.
                        None => next = Instant::now(),
                    }
                }
            })
            .ok()?;
        Some(Stream { stop, destination })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stamp_reads_back() {
        let (w, h) = (320, 240);
        let mut yuv = vec![90u8; w * h * 3 / 2];
        for ms in [0u16, 1, 12345, 65535] {
            paint_stamp(&mut yuv, w, ms);
            assert_eq!(read_stamp(&yuv[..w * h], w), Some(ms));
        }
        assert_eq!(read_stamp(&yuv[..100], 10), None);
    }
}
