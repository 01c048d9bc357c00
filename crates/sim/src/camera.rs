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
}

impl Default for VideoOptions {
    fn default() -> Self {
        VideoOptions { width: 960, height: 720, fps: 30 }
    }
}

/// What every camera of a fleet shares: the room and the rays of one resolution.
pub struct Optics {
    pub scene: Scene,
    pub rays: Rays,
    pub opts: VideoOptions,
}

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
    /// Starts sending to `destination` from `bind` (the drone's address, any port).
    pub fn start(optics: Arc<Optics>, truth: watch::Receiver<Truth>, bind: SocketAddr, destination: SocketAddr) -> Option<Stream> {
        let socket = std::net::UdpSocket::bind(bind).ok()?;
        let o = optics.opts;
        let mut enc = video::encoder::Encoder::new(o.width as usize, o.height as usize, o.fps, o.fps, 1_000_000 * (o.width as usize * o.height as usize) / (960 * 720) + 200_000).ok()?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        std::thread::Builder::new()
            .name("sim camera".into())
            .spawn(move || {
                let period = Duration::from_secs_f64(1.0 / o.fps.max(1) as f64);
                let mut next = Instant::now();
                while !flag.load(Ordering::Relaxed) {
                    let pose = truth.borrow().pose();
                    let (w, h, yuv) = optics.scene.render(&optics.rays, &pose);
                    let p = video::Picture { width: w, height: h, yuv420p: yuv, damaged: false };
                    if let Ok(units) = enc.encode(&p) {
                        for au in units {
                            for d in video::encoder::datagrams(&au) {
                                // A lost datagram is the Wi-Fi's loss, as on the real drone.
                                let _ = socket.send_to(d, destination);
                            }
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
