//! RTSP 1.0 (RFC 2326) as far as a live H.264 camera needs it: the messages (a request or a
//! response: start line, headers, body), the SDP that describes the stream, and the client's
//! OPTIONS, DESCRIBE, SETUP (RTP over UDP) and PLAY. The Anafi serves `rtsp://<drone>/live`;
//! the simulator's Anafi serves the same with these messages.

use std::net::SocketAddr;
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpStream, UdpSocket};

/// The port RTSP listens on (the Anafi's too).
pub const PORT: u16 = 554;
/// The largest message head accepted; past it the peer is not speaking RTSP.
const MAX_HEAD: usize = 16 * 1024;

/// Why an RTSP session could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum RtspError {
    /// The URL (given) is not `rtsp://` with a host, or its host resolves to no address.
    #[error("{0:?} is not an rtsp:// URL with a host")]
    Url(String),
    /// A socket failed.
    #[error("{addr}: {source}")]
    Io {
        /// The server's `host:port`.
        addr: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// What was waited for (connecting, or a request) and how long.
    #[error("{0}: no answer within {1:?}")]
    Timeout(String, Duration),
    /// The peer sent something that is not an RTSP message, or closed the connection.
    #[error("not an RTSP message: {0}")]
    Malformed(String),
    /// The server answered a request with a status other than 200.
    #[error("{method} answered {code} {reason}")]
    Status {
        /// The request's method.
        method: String,
        /// The status code.
        code: u16,
        /// The status line's reason phrase.
        reason: String,
    },
}

/// One message: `start` is the request line or the status line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RtspMessage {
    /// The first line, without its CRLF.
    pub start: String,
    /// Header names and values in order (`Content-Length` is left out: it follows the body).
    pub headers: Vec<(String, String)>,
    /// The body (an SDP for DESCRIBE's answer), empty for most messages.
    pub body: Vec<u8>,
}

impl RtspMessage {
    /// The value of the first header named `name` (case-insensitive).
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers
            .iter()
            .find(|(k, _)| k.eq_ignore_ascii_case(name))
            .map(|(_, v)| v.as_str())
    }

    /// A request's method and URL.
    pub fn request_line(&self) -> Option<(&str, &str)> {
        let mut w = self.start.split_whitespace();
        let (m, url, v) = (w.next()?, w.next()?, w.next()?);
        v.starts_with("RTSP/").then_some((m, url))
    }

    /// A response's status code and reason.
    pub fn status(&self) -> Option<(u16, &str)> {
        let rest = self.start.strip_prefix("RTSP/1.0 ")?;
        let (code, reason) = rest.split_once(' ').unwrap_or((rest, ""));
        Some((code.parse().ok()?, reason))
    }

    /// The message as sent: start line, headers, `Content-Length` where there is a body.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut s = format!("{}\r\n", self.start);
        for (k, v) in &self.headers {
            s.push_str(&format!("{k}: {v}\r\n"));
        }
        if !self.body.is_empty() {
            s.push_str(&format!("Content-Length: {}\r\n", self.body.len()));
        }
        s.push_str("\r\n");
        let mut b = s.into_bytes();
        b.extend_from_slice(&self.body);
        b
    }

    /// Takes one whole message off the front of `buf`; `Ok(None)` while it is incomplete.
    pub fn take(buf: &mut Vec<u8>) -> Result<Option<RtspMessage>, RtspError> {
        let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") else {
            if buf.len() > MAX_HEAD {
                return Err(RtspError::Malformed(format!(
                    "{} bytes without the end of a message head",
                    buf.len()
                )));
            }
            return Ok(None);
        };
        let head = std::str::from_utf8(&buf[..end])
            .map_err(|_| RtspError::Malformed("a head that is not UTF-8".into()))?;
        let mut lines = head.split("\r\n");
        let start = lines.next().unwrap_or("").to_string();
        let mut headers = Vec::new();
        for l in lines {
            let (k, v) = l
                .split_once(':')
                .ok_or_else(|| RtspError::Malformed(format!("header line {l:?}")))?;
            headers.push((k.trim().to_string(), v.trim().to_string()));
        }
        let mut m = RtspMessage {
            start,
            headers,
            body: Vec::new(),
        };
        let length: usize = match m.header("Content-Length") {
            None => 0,
            Some(v) => v
                .parse()
                .map_err(|_| RtspError::Malformed(format!("Content-Length {v:?}")))?,
        };
        if length > MAX_HEAD {
            return Err(RtspError::Malformed(format!("a {length}-byte body")));
        }
        if buf.len() < end + 4 + length {
            return Ok(None);
        }
        m.body = buf[end + 4..end + 4 + length].to_vec();
        m.headers
            .retain(|(k, _)| !k.eq_ignore_ascii_case("Content-Length"));
        buf.drain(..end + 4 + length);
        Ok(Some(m))
    }

    /// A response to `request` with its CSeq.
    pub fn response(request: &RtspMessage, code: u16, reason: &str) -> RtspMessage {
        let mut headers = Vec::new();
        if let Some(c) = request.header("CSeq") {
            headers.push(("CSeq".to_string(), c.to_string()));
        }
        RtspMessage {
            start: format!("RTSP/1.0 {code} {reason}"),
            headers,
            body: Vec::new(),
        }
    }
}

/// The SDP of one H.264 video stream over RTP (payload type 96, 90 kHz clock, FU-A allowed).
pub fn sdp(origin_ip: &str) -> String {
    format!(
        "v=0\r\no=- 0 0 IN IP4 {origin_ip}\r\ns=live\r\nc=IN IP4 0.0.0.0\r\nt=0 0\r\n\
         m=video 0 RTP/AVP {pt}\r\na=rtpmap:{pt} H264/90000\r\n\
         a=fmtp:{pt} packetization-mode=1\r\na=control:trackID=0\r\n",
        pt = crate::rtp::PAYLOAD_TYPE
    )
}

/// The `client_port=a-b` of a SETUP's Transport header for RTP over UDP.
pub fn client_ports(transport: &str) -> Option<(u16, u16)> {
    if transport.contains("RTP/AVP/TCP") {
        return None;
    }
    let p = transport
        .split(';')
        .find_map(|f| f.trim().strip_prefix("client_port="))?;
    let (a, b) = p.split_once('-').unwrap_or((p, p));
    Some((a.parse().ok()?, b.parse().ok()?))
}

/// A playing session: the control connection (the server stops when it closes) and the socket
/// RTP arrives on.
pub struct Session {
    /// The RTSP control connection; keep it open to keep the stream playing.
    pub control: TcpStream,
    /// The socket the RTP packets arrive on.
    pub rtp: UdpSocket,
    /// The session id the server gave in SETUP's answer.
    pub id: String,
}

/// Host and port of an `rtsp://` URL (default port 554).
pub fn url_addr(url: &str) -> Result<String, RtspError> {
    let rest = url
        .strip_prefix("rtsp://")
        .ok_or_else(|| RtspError::Url(url.into()))?;
    let host = rest.split('/').next().unwrap_or("");
    if host.is_empty() {
        return Err(RtspError::Url(url.into()));
    }
    Ok(if host.contains(':') && !host.ends_with(']') {
        host.to_string()
    } else {
        format!("{host}:{PORT}")
    })
}

/// Connects to `url`, sets up its stream over UDP on `rtp_bind` (port 0: any) and plays it.
pub async fn play(url: &str, rtp_bind: SocketAddr, wait: Duration) -> Result<Session, RtspError> {
    let addr = url_addr(url)?;
    let io = |source| RtspError::Io {
        addr: addr.clone(),
        source,
    };
    // From the RTP socket's address: the camera streams to where the control connection
    // comes from.
    let server: SocketAddr = tokio::net::lookup_host(&addr)
        .await
        .map_err(io)?
        .next()
        .ok_or_else(|| RtspError::Url(url.into()))?;
    let tcp = match server {
        SocketAddr::V4(_) => tokio::net::TcpSocket::new_v4(),
        SocketAddr::V6(_) => tokio::net::TcpSocket::new_v6(),
    }
    .and_then(|t| t.bind(SocketAddr::new(rtp_bind.ip(), 0)).map(|()| t))
    .map_err(io)?;
    let mut control = tokio::time::timeout(wait, tcp.connect(server))
        .await
        .map_err(|_| RtspError::Timeout(format!("connecting to {addr}"), wait))?
        .map_err(io)?;
    let rtp = UdpSocket::bind(rtp_bind).await.map_err(io)?;
    let port = rtp.local_addr().map_err(io)?.port();
    let mut buf = Vec::new();
    let mut cseq = 0;
    let mut ask = async |method: &str,
                         target: &str,
                         extra: Vec<(String, String)>|
           -> Result<RtspMessage, RtspError> {
        cseq += 1;
        let mut headers = vec![("CSeq".to_string(), cseq.to_string())];
        headers.push(("User-Agent".into(), "airswarm".into()));
        headers.extend(extra);
        let req = RtspMessage {
            start: format!("{method} {target} RTSP/1.0"),
            headers,
            body: Vec::new(),
        };
        control.write_all(&req.to_bytes()).await.map_err(io)?;
        let reply = tokio::time::timeout(wait, async {
            let mut chunk = [0u8; 4096];
            loop {
                if let Some(m) = RtspMessage::take(&mut buf)? {
                    return Ok(m);
                }
                let n = control.read(&mut chunk).await.map_err(io)?;
                if n == 0 {
                    return Err(RtspError::Malformed(format!(
                        "{addr} closed the connection"
                    )));
                }
                buf.extend_from_slice(&chunk[..n]);
            }
        })
        .await
        .map_err(|_| RtspError::Timeout(format!("{method} {target}"), wait))??;
        match reply.status() {
            Some((200, _)) => Ok(reply),
            Some((code, reason)) => Err(RtspError::Status {
                method: method.into(),
                code,
                reason: reason.into(),
            }),
            None => Err(RtspError::Malformed(reply.start)),
        }
    };
    ask("OPTIONS", url, Vec::new()).await?;
    let described = ask(
        "DESCRIBE",
        url,
        vec![("Accept".into(), "application/sdp".into())],
    )
    .await?;
    let sdp = String::from_utf8_lossy(&described.body).into_owned();
    // The track's control URL: absolute, or relative to the presentation.
    let track = sdp
        .lines()
        .filter_map(|l| l.trim().strip_prefix("a=control:"))
        .find(|c| *c != "*")
        .map_or(url.to_string(), |c| {
            if c.starts_with("rtsp://") {
                c.to_string()
            } else {
                format!("{}/{c}", url.trim_end_matches('/'))
            }
        });
    let setup = ask(
        "SETUP",
        &track,
        vec![(
            "Transport".into(),
            format!("RTP/AVP;unicast;client_port={port}-{}", port + 1),
        )],
    )
    .await?;
    let id = setup
        .header("Session")
        .map(|s| s.split(';').next().unwrap_or("").trim().to_string())
        .ok_or_else(|| RtspError::Malformed("SETUP answered without a Session".into()))?;
    ask("PLAY", url, vec![("Session".into(), id.clone())]).await?;
    Ok(Session { control, rtp, id })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_split_from_a_stream_with_their_bodies() {
        let mut buf =
            b"RTSP/1.0 200 OK\r\nCSeq: 2\r\nContent-Length: 5\r\n\r\nv=0\r\nRTSP/1.0 200".to_vec();
        let m = RtspMessage::take(&mut buf).unwrap().unwrap();
        assert_eq!(m.status(), Some((200, "OK")));
        assert_eq!(m.header("cseq"), Some("2"));
        assert_eq!(m.body, b"v=0\r\n");
        assert_eq!(buf, b"RTSP/1.0 200");
        assert!(RtspMessage::take(&mut buf).unwrap().is_none());
        let req = RtspMessage {
            start: "SETUP rtsp://a/live/trackID=0 RTSP/1.0".into(),
            headers: vec![("CSeq".into(), "3".into())],
            body: Vec::new(),
        };
        let mut b = req.to_bytes();
        assert_eq!(RtspMessage::take(&mut b).unwrap().unwrap(), req);
        assert_eq!(
            req.request_line(),
            Some(("SETUP", "rtsp://a/live/trackID=0"))
        );
        assert!(RtspMessage::take(&mut b"GARBAGE\r\nno colon\r\n\r\n".to_vec()).is_err());
        assert!(RtspMessage::take(&mut vec![b'x'; MAX_HEAD + 1]).is_err());
    }

    #[test]
    fn transports_and_urls() {
        assert_eq!(
            client_ports("RTP/AVP;unicast;client_port=5000-5001"),
            Some((5000, 5001))
        );
        assert_eq!(client_ports("RTP/AVP/TCP;unicast;interleaved=0-1"), None);
        assert_eq!(
            url_addr("rtsp://192.168.42.1/live").unwrap(),
            "192.168.42.1:554"
        );
        assert_eq!(
            url_addr("rtsp://127.0.0.1:8554/live").unwrap(),
            "127.0.0.1:8554"
        );
        assert!(url_addr("http://x/live").is_err());
    }

    proptest::proptest! {
        /// Any bytes from a peer: a message, an error, or a wait for more; never a panic.
        #[test]
        fn no_bytes_panic_the_message_reader(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..256)) {
            let mut buf = bytes;
            buf.extend_from_slice(b"\r\n\r\n");
            while let Ok(Some(_)) = RtspMessage::take(&mut buf) {}
        }
    }
}
