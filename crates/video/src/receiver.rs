//! One drone's video: its UDP port in (a Tello's raw H.264 datagrams, or an Anafi's RTP after
//! an RTSP PLAY), decoded pictures out to any number of consumers.
//!
//! The receiving task only reads datagrams, stamps them and assembles access units; decoding
//! runs on its own thread behind a bounded queue, so a slow decoder never blocks the socket.
//! H.264 pictures refer to earlier ones, so a unit is never dropped alone: when the queue is
//! full the stream is dropped up to the next keyframe (counted), and a picture decoded from an
//! incomplete unit (an RTP packet lost), or after one, is marked damaged until that keyframe.
//! Each picture is shared (`Arc`), never copied per consumer: a latest-frame slot for those who
//! want only the newest, and a bounded queue for those who want every frame (a consumer that
//! falls behind skips the oldest).
//!
//! A station that relays its drones' video to relocalization workers does not decode at all
//! ([`Decoding::Relay`]): each access unit goes out whole, stamped with its arrival, and the
//! worker feeds it to a receiver of its own ([`Receiver::fed`]), which decodes it as if it had
//! come in over UDP.

use crate::annexb::{AccessUnit, Assembler};
use crate::decoder::{Decoder, Picture};
use crate::VideoError;
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::io::Interest;
use tokio::net::UdpSocket;
use tokio::sync::{broadcast, watch};
use tokio::task::JoinHandle;

/// A decoded picture with where it came from.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Pictures decoded so far on this stream (1 = first).
    pub seq: u64,
    /// When the first datagram of this picture arrived.
    pub arrival: Instant,
    /// When decoding finished.
    pub decoded: Instant,
    /// The picture, shared by every consumer.
    pub picture: Arc<Picture>,
}

/// An access unit as it arrived: for a consumer that decodes elsewhere.
#[derive(Debug, Clone)]
pub struct ArrivedUnit {
    /// The unit, shared by every consumer.
    pub unit: Arc<AccessUnit>,
    /// When its first datagram arrived.
    pub arrival: Instant,
    /// A datagram of it (or before it, since the last unit) was lost.
    pub incomplete: bool,
}

/// What a receiver does with the access units it assembles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decoding {
    /// Decodes them into pictures ([`Receiver::watch`], [`Receiver::subscribe`]).
    Here,
    /// Hands them on undecoded ([`Receiver::units`]); no picture is made.
    Relay,
}

/// Per-stream figures over the last two seconds, and counters since the start.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VideoStats {
    /// Datagrams received since the start.
    pub datagrams: u64,
    /// Bytes received since the start.
    pub bytes: u64,
    /// Pictures decoded a second, over the last two seconds.
    pub fps: f64,
    /// Received kbit/s, over the last two seconds.
    pub bitrate_kbit_s: f64,
    /// Mean time to decode a unit (ms), over the last two seconds' pictures.
    pub decode_ms_mean: f64,
    /// Longest time to decode a unit (ms), over the last two seconds' pictures.
    pub decode_ms_max: f64,
    /// Pictures decoded since the start.
    pub frames: u64,
    /// Units dropped because the decoder was behind.
    pub queue_drops: u64,
    /// Units skipped waiting for a keyframe (the first parameter sets).
    pub skipped: u64,
    /// Units the decoder refused.
    pub failed: u64,
    /// Pictures decoded damaged: concealed by libavcodec, or decoded from (or after) a unit
    /// that lost a packet, until the next keyframe.
    pub damaged: u64,
    /// Bytes outside any NAL unit.
    pub stray_bytes: u64,
    /// RTP only: packets missing from the sequence.
    pub packets_lost: u64,
    /// RTP only: packets that were not H.264 over RTP.
    pub packets_malformed: u64,
}

impl VideoStats {
    /// Pictures that did not come out whole.
    pub fn frames_lost(&self) -> u64 {
        self.queue_drops + self.skipped + self.failed + self.damaged
    }
}

#[derive(Default)]
struct Window {
    frames: VecDeque<(Instant, f64)>,
    bytes: VecDeque<(Instant, usize)>,
}

impl Window {
    fn trim(&mut self, now: Instant) {
        let old = |t: &Instant| now.duration_since(*t) > Duration::from_secs(2);
        while self.frames.front().is_some_and(|f| old(&f.0)) {
            self.frames.pop_front();
        }
        while self.bytes.front().is_some_and(|b| old(&b.0)) {
            self.bytes.pop_front();
        }
    }
}

struct Shared {
    stats: Mutex<VideoStats>,
    window: Mutex<Window>,
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// A running receiver; dropping it stops the socket task (the decoder thread follows).
pub struct Receiver {
    /// The address receiving (the bound port; for RTSP, the address asked from, port 0).
    pub addr: SocketAddr,
    latest: watch::Receiver<Option<Frame>>,
    frames: broadcast::Sender<Frame>,
    units: broadcast::Sender<ArrivedUnit>,
    shared: Arc<Shared>,
    task: Option<JoinHandle<()>>,
}

impl Drop for Receiver {
    fn drop(&mut self) {
        if let Some(t) = &self.task {
            t.abort();
        }
    }
}

/// The bounded queue to the decoder, and whether the stream is being dropped to the next
/// keyframe because it was full.
struct Queue {
    units: Units,
    resync: bool,
}

impl Queue {
    /// Queues `au`, or drops it (counted) while the decoder is behind, up to a keyframe.
    fn offer(&mut self, au: AccessUnit, arrival: Instant, incomplete: bool, shared: &Shared) {
        self.resync &= !au.keyframe;
        if self.resync || self.units.try_send((au, arrival, incomplete)).is_err() {
            self.resync = true;
            lock(&shared.stats).queue_drops += 1;
        }
    }
}

/// Where a [`Receiver::fed`] receiver's access units come from: its owner pushes them.
pub struct UnitFeed {
    queue: Queue,
    shared: Arc<Shared>,
}

impl UnitFeed {
    /// Hands `au` to the decoder, as the UDP receiver does with one it assembled: `arrival` is
    /// when its picture came (it becomes the frame's), `incomplete` that data was lost before
    /// it. While the decoder is behind the stream is dropped to the next keyframe (counted).
    pub fn push(&mut self, au: AccessUnit, arrival: Instant, incomplete: bool) {
        {
            let mut s = lock(&self.shared.stats);
            s.datagrams += 1;
            s.bytes += au.bytes.len() as u64;
        }
        lock(&self.shared.window)
            .bytes
            .push_back((Instant::now(), au.bytes.len()));
        self.queue.offer(au, arrival, incomplete, &self.shared);
    }
}

/// How datagrams become Annex-B bytes.
enum Unpack {
    /// The Tello: the stream itself, cut into datagrams.
    Raw(Assembler),
    /// RTP packets of H.264 (the Anafi).
    Rtp(crate::rtp::Depacketizer, Assembler),
}

impl Unpack {
    /// Packets known lost so far (RTP numbers its packets; the Tello's stream cannot tell).
    fn lost(&self) -> u64 {
        match self {
            Unpack::Raw(_) => 0,
            Unpack::Rtp(rtp, _) => rtp.stats.lost + rtp.stats.malformed,
        }
    }

    fn push(&mut self, datagram: &[u8], shared: &Shared) -> Vec<AccessUnit> {
        match self {
            Unpack::Raw(asm) => {
                let out = asm.push_datagram(datagram);
                lock(&shared.stats).stray_bytes = asm.skipped_bytes;
                out
            }
            Unpack::Rtp(rtp, asm) => {
                let (bytes, marker) = rtp.push(datagram);
                // Every datagram is a chunk, even an empty one, so chunk and datagram indices
                // (the arrival times) stay in step.
                let out = asm.push(&bytes, marker);
                let mut s = lock(&shared.stats);
                s.stray_bytes = asm.skipped_bytes;
                (s.packets_lost, s.packets_malformed) = (rtp.stats.lost, rtp.stats.malformed);
                out
            }
        }
    }
}

/// A unit for the decoder (or the relay): when its first datagram arrived, and whether a
/// datagram of it (or before it, since the last unit) was lost.
type Unit = (AccessUnit, Instant, bool);
type Units = std::sync::mpsc::SyncSender<Unit>;

/// Units the decoder may fall behind by (a second at 30 frames a second) before the stream is
/// dropped to the next keyframe.
const DECODE_QUEUE: usize = 30;

impl Receiver {
    /// Binds `addr` (the drone's video port on the station) and starts receiving.
    pub async fn start(addr: SocketAddr) -> Result<Receiver, VideoError> {
        Receiver::start_with(addr, Decoding::Here).await
    }

    /// [`Receiver::start`], decoding or relaying as `decoding` says.
    pub async fn start_with(addr: SocketAddr, decoding: Decoding) -> Result<Receiver, VideoError> {
        let socket = UdpSocket::bind(addr)
            .await
            .map_err(|source| VideoError::Bind { addr, source })?;
        let addr = socket.local_addr().unwrap_or(addr);
        let (receiver, queue) = Receiver::spawn(addr, decoding)?;
        let shared = receiver.shared.clone();
        Ok(receiver.running(async move {
            let mut unpack = Unpack::Raw(Assembler::new());
            receive_loop(&socket, &mut unpack, queue, &shared, None).await;
        }))
    }

    /// Plays `url` (an Anafi's `rtsp://<drone>/live`) with RTP arriving on a port of `bind`,
    /// and keeps it playing: until the camera answers, and again after 5 s without a packet,
    /// it asks once a second. `addr` is then the address asked from, port 0.
    pub fn start_rtsp(
        url: &str,
        bind: std::net::IpAddr,
        decoding: Decoding,
    ) -> Result<Receiver, VideoError> {
        let addr = SocketAddr::new(bind, 0);
        let url = url.to_string();
        let (receiver, mut queue) = Receiver::spawn(addr, decoding)?;
        let shared = receiver.shared.clone();
        Ok(receiver.running(async move {
            let mut unpack = Unpack::Rtp(crate::rtp::Depacketizer::new(), Assembler::new());
            loop {
                match crate::rtsp::play(&url, addr, Duration::from_secs(3)).await {
                    Ok(session) => {
                        let silence = Some(Duration::from_secs(5));
                        queue =
                            receive_loop(&session.rtp, &mut unpack, queue, &shared, silence).await;
                    }
                    Err(_) => tokio::time::sleep(Duration::from_secs(1)).await,
                }
            }
        }))
    }

    /// A receiver with no socket: its owner pushes access units into the [`UnitFeed`] (a
    /// worker decoding a stream the station relays over ROS 2), and it decodes them as
    /// [`Receiver::start`]'s do. `name` names its decoder thread; `queue` units may wait for
    /// it (a burst of a whole group of pictures, from its keyframe, must fit).
    pub fn fed(name: &str, queue: usize) -> Result<(UnitFeed, Receiver), VideoError> {
        let addr = SocketAddr::from(([0, 0, 0, 0], 0));
        let (receiver, queue) = Receiver::spawn_named(addr, name, Decoding::Here, queue)?;
        let shared = receiver.shared.clone();
        Ok((UnitFeed { queue, shared }, receiver))
    }

    fn spawn(addr: SocketAddr, decoding: Decoding) -> Result<(Receiver, Queue), VideoError> {
        Receiver::spawn_named(addr, &format!("video {addr}"), decoding, DECODE_QUEUE)
    }

    fn spawn_named(
        addr: SocketAddr,
        name: &str,
        decoding: Decoding,
        queue: usize,
    ) -> Result<(Receiver, Queue), VideoError> {
        let (latest_tx, latest) = watch::channel(None);
        let (frames, _) = broadcast::channel(32);
        let (units, _) = broadcast::channel(64);
        let shared = Arc::new(Shared {
            stats: Mutex::new(VideoStats::default()),
            window: Mutex::new(Window::default()),
        });
        let (units_tx, units_rx) = std::sync::mpsc::sync_channel::<Unit>(queue);
        {
            let (shared, frames, units) = (shared.clone(), frames.clone(), units.clone());
            std::thread::Builder::new()
                .name(name.to_string())
                .spawn(move || match decoding {
                    Decoding::Here => decode_loop(units_rx, latest_tx, frames, shared),
                    Decoding::Relay => relay_loop(units_rx, units, shared),
                })
                .map_err(|source| VideoError::Bind { addr, source })?;
        }
        let queue = Queue {
            units: units_tx,
            resync: false,
        };
        let receiver = Receiver {
            addr,
            latest,
            frames,
            units,
            shared,
            task: None,
        };
        Ok((receiver, queue))
    }

    /// The receiver with its socket task running.
    fn running(mut self, run: impl std::future::Future<Output = ()> + Send + 'static) -> Receiver {
        self.task = Some(tokio::spawn(run));
        self
    }

    /// Every access unit from now on, undecoded, when relaying (a consumer more than 64 behind
    /// loses the oldest).
    pub fn units(&self) -> broadcast::Receiver<ArrivedUnit> {
        self.units.subscribe()
    }

    /// The newest picture, without waiting.
    pub fn latest(&self) -> Option<Frame> {
        self.latest.borrow().clone()
    }

    /// A slot that always holds the newest picture.
    pub fn watch(&self) -> watch::Receiver<Option<Frame>> {
        self.latest.clone()
    }

    /// Every picture from now on (a consumer more than 32 behind loses the oldest).
    pub fn subscribe(&self) -> broadcast::Receiver<Frame> {
        self.frames.subscribe()
    }

    /// The stream's figures now (rates over the last two seconds, counters since the start).
    pub fn stats(&self) -> VideoStats {
        let mut s = lock(&self.shared.stats).clone();
        let mut w = lock(&self.shared.window);
        w.trim(Instant::now());
        let span = |first: Option<Instant>| {
            first
                .map_or(0.0, |f| Instant::now().duration_since(f).as_secs_f64())
                .max(1e-3)
        };
        s.fps = if w.frames.len() > 1 {
            (w.frames.len() - 1) as f64 / span(w.frames.front().map(|f| f.0))
        } else {
            0.0
        };
        s.bitrate_kbit_s = w.bytes.iter().map(|b| b.1).sum::<usize>() as f64 * 8.0
            / 1000.0
            / span(w.bytes.front().map(|b| b.0)).max(1.0);
        let times: Vec<f64> = w.frames.iter().map(|f| f.1).collect();
        if !times.is_empty() {
            s.decode_ms_mean = times.iter().sum::<f64>() / times.len() as f64;
            s.decode_ms_max = times.iter().copied().fold(0.0, f64::max);
        }
        s
    }
}

/// Asks the kernel to stamp each datagram's arrival (SO_TIMESTAMPNS); false where it cannot.
fn stamp_arrivals(socket: &UdpSocket) -> bool {
    nix::sys::socket::setsockopt(socket, nix::sys::socket::sockopt::ReceiveTimestampns, &true)
        .is_ok()
}

/// One datagram into `buf` without waiting, with the kernel's arrival stamp when it gave one
/// (as an `Instant`: its age against the wall clock, taken from now).
fn recv_stamped(socket: &UdpSocket, buf: &mut [u8]) -> std::io::Result<(usize, Option<Instant>)> {
    use nix::sys::socket::{recvmsg, ControlMessageOwned, MsgFlags, SockaddrStorage};
    use std::os::fd::AsRawFd;
    let mut iov = [std::io::IoSliceMut::new(buf)];
    let mut space = nix::cmsg_space!(nix::sys::time::TimeSpec);
    let msg = recvmsg::<SockaddrStorage>(
        socket.as_raw_fd(),
        &mut iov,
        Some(&mut space),
        MsgFlags::MSG_DONTWAIT,
    )
    .map_err(std::io::Error::from)?;
    let stamp = msg.cmsgs().ok().and_then(|mut c| {
        c.find_map(|m| match m {
            ControlMessageOwned::ScmTimestampns(ts) => Some(ts),
            _ => None,
        })
    });
    let arrived = stamp.and_then(|ts| {
        let at = std::time::UNIX_EPOCH
            + Duration::new(ts.tv_sec().max(0) as u64, ts.tv_nsec().max(0) as u32);
        let age = std::time::SystemTime::now().duration_since(at).ok()?;
        Instant::now().checked_sub(age)
    });
    Ok((msg.bytes, arrived))
}

/// Receives into `queue` until `silence` passes without a datagram (never, without one), and
/// gives the queue back.
async fn receive_loop(
    socket: &UdpSocket,
    unpack: &mut Unpack,
    mut queue: Queue,
    shared: &Shared,
    silence: Option<Duration>,
) -> Queue {
    stamp_arrivals(socket);
    let mut buf = vec![0u8; 65536];
    // Arrival time of each datagram since the oldest one a unit in progress may start in.
    let mut arrivals: VecDeque<(u64, Instant)> = VecDeque::new();
    let mut index = 0u64;
    let mut lost_before = unpack.lost();
    loop {
        let read = socket.async_io(Interest::READABLE, || recv_stamped(socket, &mut buf));
        let received = match silence {
            None => read.await,
            Some(s) => match tokio::time::timeout(s, read).await {
                Ok(r) => r,
                Err(_) => return queue,
            },
        };
        let Ok((n, kernel)) = received else {
            continue;
        };
        // When the datagram reached the socket, not when this task got to it: a busy station
        // reads late, and a picture's stamp is its age for the controller and the recording.
        let now = kernel.unwrap_or_else(Instant::now);
        arrivals.push_back((index, now));
        index += 1;
        {
            let mut s = lock(&shared.stats);
            s.datagrams += 1;
            s.bytes += n as u64;
        }
        lock(&shared.window).bytes.push_back((now, n));
        for au in unpack.push(&buf[..n], shared) {
            let arrival = arrivals
                .iter()
                .find(|a| a.0 == au.first_chunk)
                .map_or(now, |a| a.1);
            while arrivals.front().is_some_and(|a| a.0 < au.first_chunk) {
                arrivals.pop_front();
            }
            let lost = unpack.lost();
            let incomplete = lost > lost_before;
            lost_before = lost;
            queue.offer(au, arrival, incomplete, shared);
        }
        // A stream that never completes a unit must not grow the list without bound.
        while arrivals.len() > 4096 {
            arrivals.pop_front();
        }
    }
}

/// Hands each unit on undecoded, counting them as the decoder counts pictures.
fn relay_loop(
    units: std::sync::mpsc::Receiver<Unit>,
    out: broadcast::Sender<ArrivedUnit>,
    shared: Arc<Shared>,
) {
    while let Ok((au, arrival, incomplete)) = units.recv() {
        lock(&shared.stats).frames += 1;
        lock(&shared.window).frames.push_back((Instant::now(), 0.0));
        // No subscriber is no error: nobody relays this drone yet.
        let _ = out.send(ArrivedUnit {
            unit: Arc::new(au),
            arrival,
            incomplete,
        });
    }
}

fn decode_loop(
    units: std::sync::mpsc::Receiver<Unit>,
    latest: watch::Sender<Option<Frame>>,
    frames: broadcast::Sender<Frame>,
    shared: Arc<Shared>,
) {
    let Ok(mut decoder) = Decoder::new() else {
        return;
    };
    let mut seq = 0;
    // A unit was incomplete: every picture refers to it until a whole keyframe.
    let mut tainted = false;
    let mut tainted_pictures = 0;
    // Ends when the receiving task (and with it the sender) is gone.
    while let Ok((au, arrival, incomplete)) = units.recv() {
        tainted = incomplete || (tainted && !au.keyframe);
        let t0 = Instant::now();
        let mut pictures = decoder.decode(&au);
        let decoded = Instant::now();
        let ms = decoded.duration_since(t0).as_secs_f64() * 1000.0;
        for p in &mut pictures {
            if tainted && !p.damaged {
                p.damaged = true;
                tainted_pictures += 1;
            }
        }
        {
            let mut s = lock(&shared.stats);
            let d = decoder.stats;
            (s.skipped, s.failed, s.damaged) = (d.skipped, d.failed, d.damaged + tainted_pictures);
            s.frames = d.pictures;
        }
        for p in pictures {
            seq += 1;
            lock(&shared.window).frames.push_back((decoded, ms));
            let f = Frame {
                seq,
                arrival,
                decoded,
                picture: Arc::new(p),
            };
            let _ = latest.send(Some(f.clone()));
            // No subscriber is no error: the latest slot still has it.
            let _ = frames.send(f);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_datagram_read_late_keeps_the_kernels_arrival() {
        let socket = UdpSocket::bind("127.0.88.1:0").await.unwrap();
        assert!(stamp_arrivals(&socket));
        // The kernel turns stamping on a moment later (deferred work): a receiver starts long
        // before its first picture.
        std::thread::sleep(Duration::from_millis(200));
        let to = socket.local_addr().unwrap();
        let sender = std::net::UdpSocket::bind("127.0.88.2:0").unwrap();
        let sent = Instant::now();
        sender.send_to(b"picture", to).unwrap();
        // The station is busy for a while before it reads the socket.
        std::thread::sleep(Duration::from_millis(300));
        let mut buf = [0u8; 64];
        let (n, arrived) = socket
            .async_io(Interest::READABLE, || recv_stamped(&socket, &mut buf))
            .await
            .unwrap();
        assert_eq!(&buf[..n], b"picture");
        let arrived = arrived.expect("the kernel stamps loopback datagrams");
        let late = Instant::now().duration_since(arrived);
        assert!(
            late >= Duration::from_millis(290),
            "read {late:?} after arrival"
        );
        assert!(arrived.duration_since(sent) < Duration::from_millis(100));
    }
}
