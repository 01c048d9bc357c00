//! A simulated drone's camera: while the drone streams, pictures of the textured room at its
//! true pose, encoded with libx264 and sent as the Tello sends them (SPS and PPS before each
//! IDR, datagrams of at most 1460 bytes, from the drone's address to the client's video port).
//! Each camera runs on its own thread so rendering never delays the protocol.
//!
//! [`VideoLink`] makes it as hard as the real one when asked ([`VideoLink::tello`]): the
//! Wi-Fi path's latency (the paper's Table II: 99-218 ms, mean 174 ms), lost datagrams (a lost
//! one damages its picture and every picture after it until the next IDR, as H.264 does), and
//! motion blur over the exposure while the drone turns or moves.

use crate::model::Truth;
use scene::{Rays, Scene};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// Resolution and rate of the simulated stream (the Tello's is 960x720 at 30 fps).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VideoOptions {
    /// Picture width, pixels.
    pub width: u32,
    /// Picture height, pixels.
    pub height: u32,
    /// Pictures per second.
    pub fps: u32,
    /// Paint each picture's capture time into its top-left corner (see [`read_stamp`]), for
    /// end-to-end latency measurements.
    pub stamp: bool,
    /// What happens to the pictures on the way.
    pub link: VideoLink,
}

impl Default for VideoOptions {
    fn default() -> Self {
        VideoOptions {
            width: 960,
            height: 720,
            fps: 30,
            stamp: false,
            link: VideoLink::IDEAL,
        }
    }
}

/// A picture size `WIDTHxHEIGHT`: even, at least 16x16 (what the encoder takes).
pub fn parse_size(s: &str) -> Result<(u32, u32), crate::SimError> {
    let bad = |why: &str| crate::SimError::Video(format!("size {s:?}: {why}"));
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| bad("expected WIDTHxHEIGHT"))?;
    let (Ok(w), Ok(h)) = (w.parse::<u32>(), h.parse::<u32>()) else {
        return Err(bad("expected WIDTHxHEIGHT in pixels"));
    };
    if w < 16 || h < 16 || w % 2 == 1 || h % 2 == 1 {
        return Err(bad("even, at least 16x16"));
    }
    Ok((w, h))
}

impl std::str::FromStr for VideoOptions {
    type Err = crate::SimError;

    /// `WIDTHxHEIGHT@FPS` (`@30` when left out), over the ideal link.
    fn from_str(s: &str) -> Result<VideoOptions, crate::SimError> {
        let (size, fps) = s.split_once('@').unwrap_or((s, "30"));
        let (width, height) = parse_size(size)?;
        let fps = match fps.parse::<u32>() {
            Ok(f) if (1..=60).contains(&f) => f,
            _ => {
                let why = format!("video {s:?}: 1 to 60 frames a second");
                return Err(crate::SimError::Video(why));
            }
        };
        Ok(VideoOptions {
            width,
            height,
            fps,
            ..VideoOptions::default()
        })
    }
}

/// What happens to the pictures between the lens and the station.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VideoLink {
    /// Capture to the datagrams leaving: a mean, a slowly varying spread around it (one
    /// standard deviation), clamped to `[min_ms, max_ms]`. Pictures never overtake each other.
    pub latency_ms: f64,
    /// The spread's standard deviation, ms.
    pub jitter_ms: f64,
    /// Shortest latency, ms.
    pub min_ms: f64,
    /// Longest latency, ms.
    pub max_ms: f64,
    /// Probability that a datagram (or RTP packet) is lost.
    pub loss: f64,
    /// Exposure time: the picture is smeared by the image motion during it (0: sharp).
    pub exposure_ms: f64,
    /// Seed of the latency walk and the losses.
    pub seed: u64,
}

impl VideoLink {
    /// A perfect link: no latency, no loss, sharp pictures.
    pub const IDEAL: VideoLink = VideoLink {
        latency_ms: 0.0,
        jitter_ms: 0.0,
        min_ms: 0.0,
        max_ms: 0.0,
        loss: 0.0,
        exposure_ms: 0.0,
        seed: 0,
    };

    /// The Tello's: the paper's measured latency (99-218 ms, mean 174 ms), one datagram in 500
    /// lost, and a 12 ms indoor exposure.
    pub fn tello() -> VideoLink {
        VideoLink {
            latency_ms: 174.0,
            jitter_ms: 25.0,
            min_ms: 99.0,
            max_ms: 218.0,
            loss: 0.002,
            exposure_ms: 12.0,
            seed: 0,
        }
    }
}

/// The link's latency, picture by picture: an AR(1) walk around the mean, so consecutive
/// pictures have similar ages as on a real link, never reordered.
struct Latency {
    link: VideoLink,
    rng: faults::Rng,
    offset_ms: f64,
    last_due: Option<Instant>,
}

impl Latency {
    fn new(link: VideoLink) -> Latency {
        Latency {
            link,
            rng: faults::Rng::new(link.seed ^ 0x7E11_0000),
            offset_ms: 0.0,
            last_due: None,
        }
    }

    /// When a picture captured at `captured` leaves.
    fn due(&mut self, captured: Instant) -> Instant {
        let l = &self.link;
        // Correlated over about ten pictures.
        const KEEP: f64 = 0.9;
        self.offset_ms =
            KEEP * self.offset_ms + (1.0 - KEEP * KEEP).sqrt() * l.jitter_ms * self.rng.gaussian();
        let ms = (l.latency_ms + self.offset_ms).clamp(l.min_ms, l.max_ms.max(l.min_ms));
        let due = captured + Duration::from_secs_f64(ms.max(0.0) / 1000.0);
        let due = self.last_due.map_or(due, |d| due.max(d));
        self.last_due = Some(due);
        due
    }
}

/// Drops datagrams with the link's loss probability.
pub struct Lossy {
    rng: faults::Rng,
    loss: f64,
}

impl Lossy {
    /// Losses at `link.loss`, seeded from `link.seed`.
    pub fn new(link: &VideoLink) -> Lossy {
        Lossy {
            rng: faults::Rng::new(link.seed ^ 0x1055_0000),
            loss: link.loss,
        }
    }

    /// Whether the next datagram gets through.
    pub fn passes(&mut self) -> bool {
        !(self.loss > 0.0 && self.rng.unit() < self.loss)
    }
}

/// Smears the luma plane by the image motion over the exposure: `dx`, `dy` pixels of motion
/// become a box of that length along each axis (chroma keeps its colour; the relocalizer reads
/// luma).
fn blur(yuv: &mut [u8], width: usize, height: usize, dx: f64, dy: f64) {
    let (bx, by) = (dx.abs().round() as usize, dy.abs().round() as usize);
    let Some(y) = yuv.get_mut(..width * height) else {
        return;
    };
    if bx >= 2 {
        let mut row = vec![0u32; width + 1];
        for r in 0..height {
            let line = &mut y[r * width..(r + 1) * width];
            for (i, v) in line.iter().enumerate() {
                row[i + 1] = row[i] + u32::from(*v);
            }
            for (i, v) in line.iter_mut().enumerate() {
                let (a, b) = (i.saturating_sub(bx / 2), (i + bx - bx / 2).min(width));
                *v = ((row[b] - row[a]) / (b - a) as u32) as u8;
            }
        }
    }
    if by >= 2 {
        let mut col = vec![0u32; height + 1];
        for c in 0..width {
            for r in 0..height {
                col[r + 1] = col[r] + u32::from(y[r * width + c]);
            }
            for r in 0..height {
                let (a, b) = (r.saturating_sub(by / 2), (r + by - by / 2).min(height));
                y[r * width + c] = ((col[b] - col[a]) / (b - a) as u32) as u8;
            }
        }
    }
}

/// The image motion in pixels over `exposure_s` between two poses `dt_s` apart: yaw sweeps
/// the picture sideways, and motion across the view at a typical 2 m depth shifts it.
fn image_motion(before: &Truth, now: &Truth, dt_s: f64, fx: f64, exposure_s: f64) -> (f64, f64) {
    if dt_s <= 0.0 {
        return (0.0, 0.0);
    }
    const DEPTH_M: f64 = 2.0;
    let yaw_rate = geometry::wrap_rad(now.yaw_rad - before.yaw_rad) / dt_s;
    let (s, c) = now.yaw_rad.sin_cos();
    let [vx, vy, vz] = now.velocity_m_s;
    let lateral = -s * vx + c * vy;
    let dx = fx * (yaw_rate + lateral / DEPTH_M) * exposure_s;
    let dy = fx * vz / DEPTH_M * exposure_s;
    (dx, dy)
}

/// The stamp: 16 bits of milliseconds (modulo 65536) as 16 black or white 16x16 squares in the
/// top row, big enough to survive H.264 compression.
const STAMP_BITS: usize = 16;
const STAMP_BLOCK: usize = 16;
/// The narrowest picture that carries a readable capture stamp (16 blocks of 16 pixels).
pub const STAMP_MIN_WIDTH: u32 = (STAMP_BITS * STAMP_BLOCK) as u32;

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
    /// The textured room.
    pub scene: Scene,
    /// The camera's ray for every pixel at the stream's resolution.
    pub rays: Rays,
    /// The stream's settings.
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
    shots: Shots,
    epoch: Instant,
    stream: Option<Stream>,
    failed: Option<SocketAddr>,
}

impl Follower {
    /// A camera that renders the drone at `truth`, sends from `bind`, stamps from `epoch` and
    /// notes its pictures in `shots`.
    pub fn new(
        optics: Arc<Optics>,
        truth: watch::Receiver<Truth>,
        bind: SocketAddr,
        epoch: tokio::time::Instant,
        shots: Shots,
    ) -> Follower {
        Follower {
            optics,
            truth,
            bind,
            shots,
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
                    self.shots.clone(),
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

/// One picture a camera took: where the drone truly was, and when its first datagram left.
/// For scoring what a station made of the pictures; nothing of it is sent.
#[derive(Debug, Clone, Copy)]
pub struct Shot {
    /// When its first datagram left.
    pub leaves: Instant,
    /// The drone's true pose when the picture was taken.
    pub pose: geometry::Pose,
    /// In the air and done taking off (not on the ground, taking off or landing).
    pub flying: bool,
}

/// A camera's recent pictures (the last ten minutes at 30 fps), oldest first.
#[derive(Clone, Default)]
pub struct Shots(Arc<std::sync::Mutex<std::collections::VecDeque<Shot>>>);

impl Shots {
    const KEPT: usize = 18_000;

    fn push(&self, shot: Shot) {
        let mut q = self.0.lock().unwrap_or_else(|e| e.into_inner());
        if q.len() == Self::KEPT {
            q.pop_front();
        }
        q.push_back(shot);
    }

    /// The pictures kept, oldest first.
    pub fn snapshot(&self) -> Vec<Shot> {
        let q = self.0.lock().unwrap_or_else(|e| e.into_inner());
        q.iter().copied().collect()
    }
}

/// The picture in `shots` (oldest first) that a frame arriving at `arrival` is: the last one
/// whose first datagram left at or before it. Pictures never overtake each other.
pub fn shot_arriving(shots: &[Shot], arrival: Instant) -> Option<&Shot> {
    let n = shots.partition_point(|s| s.leaves <= arrival);
    n.checked_sub(1).map(|i| &shots[i])
}

/// Where a camera's access units go, with their capture time since the fleet's epoch.
pub type Sink = Box<dyn FnMut(&[u8], Duration) + Send>;

/// Hands a unit on with its capture time, noting its picture in the camera's [`Shots`].
type Deliver = Box<dyn FnMut(&[u8], Duration, Shot) + Send>;

/// How the camera thread hands on a unit: to the sink at once, or to the link's thread with
/// the time it may leave.
enum Out {
    Now(Deliver),
    Later(std::sync::mpsc::Sender<(Instant, Vec<u8>, Duration, Shot)>),
}

/// A running camera; dropping it stops the stream.
pub struct Stream {
    stop: Arc<AtomicBool>,
    /// Where the stream goes (the client's video port).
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
        shots: Shots,
    ) -> Option<Stream> {
        let socket = std::net::UdpSocket::bind(bind).ok()?;
        let mut lossy = Lossy::new(&optics.opts.link);
        let send = move |au: &[u8], _: Duration| {
            for d in video::encoder::datagrams(au) {
                if lossy.passes() {
                    let _ = socket.send_to(d, destination);
                }
            }
        };
        Stream::start_with(
            optics,
            truth,
            destination,
            epoch,
            Box::new(send),
            Some(shots),
        )
    }

    /// Renders and encodes at the stream's rate on a thread of its own, handing each access
    /// unit to `send` with its capture time since `epoch`, and noting each picture in `shots`
    /// where someone scores them.
    pub fn start_with(
        optics: Arc<Optics>,
        truth: watch::Receiver<Truth>,
        destination: SocketAddr,
        epoch: Instant,
        mut send: Sink,
        shots: Option<Shots>,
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
        let link = o.link;
        // The link's latency on a thread of its own: rendering keeps its rate while pictures
        // wait to leave.
        let delayed = link.latency_ms > 0.0 || link.max_ms > 0.0;
        let mut deliver = move |au: &[u8], captured: Duration, shot: Shot| {
            if let Some(shots) = &shots {
                shots.push(Shot {
                    leaves: Instant::now(),
                    ..shot
                });
            }
            send(au, captured);
        };
        let mut out = if delayed {
            let (tx, rx) = std::sync::mpsc::channel::<(Instant, Vec<u8>, Duration, Shot)>();
            std::thread::Builder::new()
                .name("sim video link".into())
                .spawn(move || {
                    while let Ok((due, au, captured, shot)) = rx.recv() {
                        if let Some(wait) = due.checked_duration_since(Instant::now()) {
                            std::thread::sleep(wait);
                        }
                        deliver(&au, captured, shot);
                    }
                })
                .ok()?;
            Out::Later(tx)
        } else {
            Out::Now(Box::new(deliver))
        };
        let fx = optics.rays.camera.fx;
        std::thread::Builder::new()
            .name("sim camera".into())
            .spawn(move || {
                let period = Duration::from_secs_f64(1.0 / o.fps.max(1) as f64);
                let mut next = Instant::now();
                let mut latency = Latency::new(link);
                let mut previous: Option<(Truth, Instant)> = None;
                while !flag.load(Ordering::Relaxed) {
                    let truth_now = truth.borrow().clone();
                    let at = Instant::now();
                    let captured = epoch.elapsed();
                    let pose = truth_now.pose();
                    let flying = truth_now.flight == crate::FlightPhase::Flying;
                    let (w, h, mut yuv) = optics.scene.render_tilted(
                        &optics.rays,
                        &pose,
                        truth_now.pitch_deg,
                        truth_now.roll_deg,
                    );
                    if link.exposure_ms > 0.0 {
                        if let Some((before, then)) = &previous {
                            let dt = at.duration_since(*then).as_secs_f64();
                            let (dx, dy) =
                                image_motion(before, &truth_now, dt, fx, link.exposure_ms / 1000.0);
                            blur(&mut yuv, w, h, dx, dy);
                        }
                    }
                    previous = Some((truth_now, at));
                    if o.stamp {
                        paint_stamp(&mut yuv, w, (captured.as_millis() % 65536) as u16);
                    }
                    let p = video::Picture {
                        width: w,
                        height: h,
                        yuv420p: yuv,
                        damaged: false,
                    };
                    let shot = Shot {
                        leaves: at,
                        pose,
                        flying,
                    };
                    if let Ok(units) = enc.encode(&p) {
                        for au in units {
                            match &mut out {
                                Out::Later(link) => {
                                    let _ = link.send((latency.due(at), au, captured, shot));
                                }
                                Out::Now(deliver) => deliver(&au, captured, shot),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tello_link_has_the_papers_latency_and_never_reorders() {
        let mut l = Latency::new(VideoLink::tello());
        let t0 = Instant::now();
        let mut last = t0;
        let mut ms = Vec::new();
        for k in 0..3000u64 {
            let captured = t0 + Duration::from_millis(33 * k);
            let due = l.due(captured);
            assert!(due >= last, "picture {k} overtook the one before");
            last = due;
            ms.push(due.duration_since(captured).as_secs_f64() * 1000.0);
        }
        let mean = ms.iter().sum::<f64>() / ms.len() as f64;
        let (lo, hi) = ms
            .iter()
            .fold((f64::MAX, 0.0f64), |(a, b), v| (a.min(*v), b.max(*v)));
        assert!((mean - 174.0).abs() < 8.0, "mean {mean}");
        assert!(lo >= 99.0 && hi <= 218.0 + 33.0, "{lo}..{hi}");
        let mut lossy = Lossy::new(&VideoLink::tello());
        let lost = (0..100_000).filter(|_| !lossy.passes()).count();
        assert!((150..250).contains(&lost), "{lost} of 100000 lost");
    }

    #[test]
    fn motion_smears_an_edge_along_it() {
        let (w, h) = (64, 8);
        let sharp: Vec<u8> = (0..w * h * 3 / 2)
            .map(|i| if i < w * h && i % w >= 32 { 200 } else { 50 })
            .collect();
        let mut turned = sharp.clone();
        // A yaw of 90 deg/s over 12 ms at fx 460 px: about 9 pixels.
        let before = Truth {
            yaw_rad: 0.0,
            ..Default::default()
        };
        let now = Truth {
            yaw_rad: (90.0f64).to_radians() / 30.0,
            ..Default::default()
        };
        let (dx, dy) = image_motion(&before, &now, 1.0 / 30.0, 460.0, 0.012);
        assert!((dx - 8.67).abs() < 0.1 && dy == 0.0, "{dx} {dy}");
        blur(&mut turned, w, h, dx, dy);
        let row = &turned[..w];
        assert_eq!(
            (row[20], row[45]),
            (50, 200),
            "far from the edge: unchanged"
        );
        assert!(
            row[31] > 60 && row[31] < 190 && row[33] > 60 && row[33] < 190,
            "{row:?}"
        );
        assert_eq!(turned[w * h..], sharp[w * h..], "chroma kept");
    }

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
