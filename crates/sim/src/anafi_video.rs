//! A simulated Anafi's camera over RTSP, as the real one serves it: `rtsp://<drone>/live` on
//! TCP 554, one H.264 track over RTP/UDP (SETUP with `client_port`), streamed from PLAY until
//! TEARDOWN or until the control connection closes. The pictures are the same rendered room
//! as a simulated Tello's, from the Anafi's true pose.

use crate::camera::{Optics, Stream};
use crate::Truth;
use std::net::{IpAddr, SocketAddr};
use std::sync::Arc;
use std::time::Instant;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::watch;
use video::rtsp::{client_ports, sdp, RtspMessage};

/// Serves RTSP on `listener` until `stop` turns true; each client gets its own stream.
pub(crate) async fn serve(
    listener: TcpListener,
    optics: Arc<Optics>,
    truth: watch::Receiver<Truth>,
    epoch: Instant,
    mut stop: watch::Receiver<bool>,
) {
    let mut sessions = 0u32;
    loop {
        tokio::select! {
            _ = stop.changed() => return,
            Ok((s, peer)) = listener.accept() => {
                sessions += 1;
                let (optics, truth) = (optics.clone(), truth.clone());
                let id = format!("{:08X}", 0x5A1F_0000u32 ^ sessions);
                let stop = stop.clone();
                tokio::spawn(async move {
                    tokio::select! {
                        _ = client(s, peer.ip(), optics, truth, epoch, id) => {}
                        _ = wait_stop(stop) => {}
                    }
                });
            }
        }
    }
}

async fn wait_stop(mut stop: watch::Receiver<bool>) {
    while !*stop.borrow() {
        if stop.changed().await.is_err() {
            return;
        }
    }
}

/// One control connection; the stream it started stops when it returns.
async fn client(
    mut s: TcpStream,
    peer: IpAddr,
    optics: Arc<Optics>,
    truth: watch::Receiver<Truth>,
    epoch: Instant,
    session: String,
) {
    let Ok(local) = s.local_addr() else { return };
    let mut buf = Vec::new();
    let mut chunk = [0u8; 4096];
    let mut destination: Option<SocketAddr> = None;
    let mut rtp: Option<std::net::UdpSocket> = None;
    let mut stream: Option<Stream> = None;
    loop {
        let req = match RtspMessage::take(&mut buf) {
            Ok(Some(m)) => m,
            Ok(None) => match s.read(&mut chunk).await {
                Ok(0) | Err(_) => return,
                Ok(n) => {
                    buf.extend_from_slice(&chunk[..n]);
                    continue;
                }
            },
            // Not RTSP: the real drone hangs up too.
            Err(_) => return,
        };
        let Some((method, url)) = req.request_line() else {
            return;
        };
        let mut reply = RtspMessage::response(&req, 200, "OK");
        match method {
            "OPTIONS" => reply.headers.push((
                "Public".into(),
                "OPTIONS, DESCRIBE, SETUP, PLAY, TEARDOWN, GET_PARAMETER".into(),
            )),
            "DESCRIBE" if url.trim_end_matches('/').ends_with("/live") => {
                reply
                    .headers
                    .push(("Content-Type".into(), "application/sdp".into()));
                reply.headers.push((
                    "Content-Base".into(),
                    format!("{}/", url.trim_end_matches('/')),
                ));
                reply.body = sdp(&local.ip().to_string()).into_bytes();
            }
            "DESCRIBE" => reply = RtspMessage::response(&req, 404, "Not Found"),
            "SETUP" => {
                let ports = req.header("Transport").and_then(client_ports);
                let socket = std::net::UdpSocket::bind(SocketAddr::new(local.ip(), 0));
                match (ports, socket) {
                    (Some((a, b)), Ok(socket)) => {
                        let p = socket.local_addr().map_or(0, |l| l.port());
                        destination = Some(SocketAddr::new(peer, a));
                        rtp = Some(socket);
                        reply.headers.push((
                            "Transport".into(),
                            format!(
                                "RTP/AVP;unicast;client_port={a}-{b};server_port={p}-{}",
                                p.wrapping_add(1)
                            ),
                        ));
                        reply
                            .headers
                            .push(("Session".into(), format!("{session};timeout=60")));
                    }
                    // RTP over the control connection (interleaved) is not served.
                    _ => reply = RtspMessage::response(&req, 461, "Unsupported Transport"),
                }
            }
            "PLAY" | "TEARDOWN" | "GET_PARAMETER" | "SET_PARAMETER"
                if req
                    .header("Session")
                    .is_some_and(|v| !v.starts_with(&session)) =>
            {
                reply = RtspMessage::response(&req, 454, "Session Not Found");
            }
            "PLAY" => match (destination, rtp.take()) {
                (Some(to), Some(socket)) => {
                    let mut packets = video::rtp::Packetizer::new(0x4E41_4649);
                    let mut lossy = crate::camera::Lossy::new(&optics.opts.link);
                    let send = move |au: &[u8], captured: std::time::Duration| {
                        let ts = (captured.as_secs_f64() * 90_000.0) as u64 as u32;
                        for p in packets.packetize(au, ts) {
                            if lossy.passes() {
                                let _ = socket.send_to(&p, to);
                            }
                        }
                    };
                    stream = Stream::start_with(
                        optics.clone(),
                        truth.clone(),
                        to,
                        epoch,
                        Box::new(send),
                        // Nobody scores the Anafi's pictures: no log of them.
                        None,
                    );
                    if stream.is_none() {
                        reply = RtspMessage::response(&req, 500, "Internal Server Error");
                    } else {
                        reply.headers.push(("Session".into(), session.clone()));
                        reply.headers.push(("Range".into(), "npt=0.000-".into()));
                    }
                }
                // Playing already: nothing changes.
                _ if stream.is_some() => {}
                _ => reply = RtspMessage::response(&req, 455, "Method Not Valid in This State"),
            },
            "TEARDOWN" => {
                stream = None;
                destination = None;
            }
            "GET_PARAMETER" | "SET_PARAMETER" => {}
            _ => reply = RtspMessage::response(&req, 501, "Not Implemented"),
        }
        if s.write_all(&reply.to_bytes()).await.is_err() {
            return;
        }
    }
}
