//! Which requests the dashboard serves: a service on localhost is reachable from every web page
//! the operator's browser opens, so every request names this dashboard in `Host` (no DNS
//! rebinding), and every request that changes anything, and the WebSocket, comes from the
//! dashboard's own page (`Origin`, or `Referer` without one) with a JSON body (which a cross-site
//! form or a `no-cors` fetch cannot send). The rules are pure functions of the request's headers.

use axum::http::{header, HeaderMap, Method};
use std::net::{IpAddr, SocketAddr};

/// Why a request was refused; each kind is counted.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refusal {
    /// `Host` names something other than this dashboard (DNS rebinding, or a name not allowed).
    Host(String),
    /// A change or the WebSocket from another site, or with no `Origin` and no `Referer`.
    Origin(String),
    /// A change whose body is not declared as JSON.
    ContentType(String),
}

impl Refusal {
    /// `host`, `origin` or `content_type`: the name it is counted under.
    pub fn kind(&self) -> &'static str {
        match self {
            Refusal::Host(_) => "host",
            Refusal::Origin(_) => "origin",
            Refusal::ContentType(_) => "content_type",
        }
    }

    /// What was wrong with the request, for the answer and the event list.
    pub fn reason(&self) -> &str {
        match self {
            Refusal::Host(r) | Refusal::Origin(r) | Refusal::ContentType(r) => r,
        }
    }
}

/// The names and addresses this dashboard answers to.
#[derive(Debug, Clone)]
pub struct HostPolicy {
    listen: SocketAddr,
    /// Lower case, without a port.
    allowed_names: Vec<String>,
}

/// What the rules look at in one request.
pub struct RequestFacts<'a> {
    /// The request's method: anything but `GET` and `HEAD` changes something.
    pub method: &'a Method,
    /// Whether it opens a WebSocket (whose Origin is checked like a change's).
    pub websocket: bool,
    /// Its headers (`Host`, `Origin`, `Referer`, `Content-Type` are read).
    pub headers: &'a HeaderMap,
}

impl HostPolicy {
    /// `listen` is the address served; `allowed_names` are further host names the user allows
    /// (e.g. `lab-pc.local`).
    pub fn new(listen: SocketAddr, allowed_names: &[String]) -> HostPolicy {
        let allowed_names = allowed_names
            .iter()
            .map(|n| n.trim().trim_end_matches('.').to_ascii_lowercase())
            .filter(|n| !n.is_empty())
            .collect();
        HostPolicy {
            listen,
            allowed_names,
        }
    }

    /// `localhost`, the allowed names, the listen address, 127.0.0.1 and ::1; listening on every
    /// interface, any IP address (a page can only reach us by an address literal through a URL
    /// that names it, which no rebinding produces).
    fn names_this(&self, name: &str) -> bool {
        if name == "localhost" || self.allowed_names.iter().any(|n| n == name) {
            return true;
        }
        match name.parse::<IpAddr>() {
            Ok(ip) => {
                self.listen.ip().is_unspecified()
                    || ip == self.listen.ip()
                    || ip == IpAddr::from([127, 0, 0, 1])
                    || ip == IpAddr::from(std::net::Ipv6Addr::LOCALHOST)
            }
            Err(_) => false,
        }
    }

    /// Checks one request; `has_token` says whether the dashboard requires its token on every
    /// action (a header no cross-site page can send), which then stands in for a missing Origin.
    pub fn check(&self, r: &RequestFacts, has_token: bool) -> Result<(), Refusal> {
        let host =
            text(r.headers, header::HOST).ok_or_else(|| Refusal::Host("no Host header".into()))?;
        let (name, port) = split_authority(host)
            .ok_or_else(|| Refusal::Host(format!("Host {host:?} is not a host name")))?;
        if !self.names_this(&name) {
            return Err(Refusal::Host(format!(
                "Host {host:?} is not this dashboard (allow a name with --allow-host)"
            )));
        }
        let changes = !matches!(*r.method, Method::GET | Method::HEAD);
        if !changes && !r.websocket {
            return Ok(());
        }
        match source_origin(r.headers) {
            Some(origin) => same_origin(&origin, &name, port)?,
            // Browsers send Origin on every WebSocket and every POST; only a script omits it.
            None if changes && has_token => {}
            None => return Err(Refusal::Origin(
                "no Origin or Referer: actions come from the dashboard's page or carry its Origin"
                    .into(),
            )),
        }
        if changes {
            let ct = text(r.headers, header::CONTENT_TYPE).unwrap_or("");
            let media = ct.split(';').next().unwrap_or("").trim();
            if !media.eq_ignore_ascii_case("application/json") {
                return Err(Refusal::ContentType(format!(
                    "Content-Type {ct:?}: actions take application/json"
                )));
            }
        }
        Ok(())
    }
}

fn text(h: &HeaderMap, name: header::HeaderName) -> Option<&str> {
    h.get(name).and_then(|v| v.to_str().ok())
}

/// `Origin`, else the origin part of `Referer` (scheme://authority).
fn source_origin(h: &HeaderMap) -> Option<String> {
    if let Some(o) = text(h, header::ORIGIN) {
        return Some(o.to_string());
    }
    let r = text(h, header::REFERER)?;
    let (scheme, rest) = r.split_once("://")?;
    let authority = rest.split(['/', '?', '#']).next()?;
    Some(format!("{scheme}://{authority}"))
}

/// The origin must be this dashboard as the request's own Host names it: same host, same port.
fn same_origin(origin: &str, host_name: &str, host_port: Option<u16>) -> Result<(), Refusal> {
    let refuse = || Refusal::Origin(format!("Origin {origin:?} is not this dashboard"));
    let (scheme, authority) = origin.split_once("://").ok_or_else(refuse)?;
    let default_port = match scheme.to_ascii_lowercase().as_str() {
        "http" => 80,
        "https" => 443,
        _ => return Err(refuse()),
    };
    let (name, port) = split_authority(authority).ok_or_else(refuse)?;
    if name == host_name && port.unwrap_or(default_port) == host_port.unwrap_or(default_port) {
        Ok(())
    } else {
        Err(refuse())
    }
}

/// `name[:port]` or `[v6][:port]` as a lower-case name without brackets or a trailing dot, and
/// the port; `None` when it is not one.
fn split_authority(a: &str) -> Option<(String, Option<u16>)> {
    let (name, port) = if let Some(rest) = a.strip_prefix('[') {
        let (v6, after) = rest.split_once(']')?;
        (v6, after.strip_prefix(':'))
    } else {
        match a.rsplit_once(':') {
            Some((n, p)) => (n, Some(p)),
            None => (a, None),
        }
    };
    let port = match port {
        Some(p) => Some(p.parse::<u16>().ok()?),
        None => None,
    };
    let name = name.trim_end_matches('.').to_ascii_lowercase();
    let valid = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '-' | ':' | '_'));
    valid.then_some((name, port))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn facts<'a>(method: &'a Method, headers: &'a HeaderMap, websocket: bool) -> RequestFacts<'a> {
        RequestFacts {
            method,
            websocket,
            headers,
        }
    }

    fn headers(pairs: &[(&'static str, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.insert(*k, v.parse().unwrap());
        }
        h
    }

    fn loopback() -> HostPolicy {
        HostPolicy::new("127.0.0.1:8088".parse().unwrap(), &["lab-pc.local".into()])
    }

    const JSON: (&str, &str) = ("content-type", "application/json");

    #[test]
    fn host_must_name_this_dashboard() {
        let p = loopback();
        for ok in [
            "127.0.0.1:8088",
            "localhost:8088",
            "LOCALHOST",
            "[::1]:8088",
            "lab-pc.local:8088",
            "lab-pc.local.",
        ] {
            assert_eq!(
                p.check(
                    &facts(&Method::GET, &headers(&[("host", ok)]), false),
                    false
                ),
                Ok(()),
                "{ok}"
            );
        }
        // DNS rebinding: a hostile name that resolves to 127.0.0.1.
        for bad in [
            "evil.example:8088",
            "evil.example",
            "127.0.0.2:8088",
            "10.0.0.5:8088",
            "localhost.evil.example",
            "bad host",
            "127.0.0.1:99999",
            "",
        ] {
            let r = p.check(
                &facts(&Method::GET, &headers(&[("host", bad)]), false),
                false,
            );
            assert!(matches!(r, Err(Refusal::Host(_))), "{bad}: {r:?}");
        }
        assert!(matches!(
            p.check(&facts(&Method::GET, &HeaderMap::new(), false), false),
            Err(Refusal::Host(_))
        ));
    }

    #[test]
    fn every_interface_answers_to_any_address_but_not_to_other_names() {
        let p = HostPolicy::new("0.0.0.0:8088".parse().unwrap(), &[]);
        for ok in ["192.168.1.20:8088", "127.0.0.1:8088", "localhost:8088"] {
            assert_eq!(
                p.check(&facts(&Method::GET, &headers(&[("host", ok)]), false), true),
                Ok(()),
                "{ok}"
            );
        }
        assert!(p
            .check(
                &facts(
                    &Method::GET,
                    &headers(&[("host", "lab-pc.local:8088")]),
                    false
                ),
                true
            )
            .is_err());
        let listen = HostPolicy::new("127.0.74.100:5000".parse().unwrap(), &[]);
        assert_eq!(
            listen.check(
                &facts(
                    &Method::GET,
                    &headers(&[("host", "127.0.74.100:5000")]),
                    false
                ),
                false
            ),
            Ok(())
        );
    }

    #[test]
    fn changes_need_the_dashboards_own_origin() {
        let p = loopback();
        let post = Method::POST;
        let own = headers(&[
            ("host", "127.0.0.1:8088"),
            ("origin", "http://127.0.0.1:8088"),
            JSON,
        ]);
        assert_eq!(p.check(&facts(&post, &own, false), false), Ok(()));
        for bad in [
            "http://evil.example",
            "http://127.0.0.1:9000",
            "http://localhost:8088",
            "http://127.0.0.1",
            "null",
            "file://",
            "chrome-extension://abc",
        ] {
            let h = headers(&[("host", "127.0.0.1:8088"), ("origin", bad), JSON]);
            let r = p.check(&facts(&post, &h, false), false);
            assert!(matches!(r, Err(Refusal::Origin(_))), "{bad}: {r:?}");
            // A token does not make another site's page trusted.
            assert!(p.check(&facts(&post, &h, false), true).is_err(), "{bad}");
        }
        // The default port is the scheme's.
        let h = headers(&[
            ("host", "localhost"),
            ("origin", "http://localhost:80"),
            JSON,
        ]);
        assert_eq!(p.check(&facts(&post, &h, false), false), Ok(()));
    }

    #[test]
    fn referer_stands_in_for_a_missing_origin_and_nothing_for_neither() {
        let p = loopback();
        let post = Method::POST;
        let h = headers(&[
            ("host", "127.0.0.1:8088"),
            ("referer", "http://127.0.0.1:8088/?x=1#token=abc"),
            JSON,
        ]);
        assert_eq!(p.check(&facts(&post, &h, false), false), Ok(()));
        let h = headers(&[
            ("host", "127.0.0.1:8088"),
            ("referer", "http://evil.example/page"),
            JSON,
        ]);
        assert!(matches!(
            p.check(&facts(&post, &h, false), false),
            Err(Refusal::Origin(_))
        ));
        // Neither: refused without a token; with one, the token check decides (a header that
        // no cross-site page can set).
        let h = headers(&[("host", "127.0.0.1:8088"), JSON]);
        assert!(matches!(
            p.check(&facts(&post, &h, false), false),
            Err(Refusal::Origin(_))
        ));
        assert_eq!(p.check(&facts(&post, &h, false), true), Ok(()));
        // Reading needs neither.
        assert_eq!(
            p.check(
                &facts(&Method::GET, &headers(&[("host", "127.0.0.1:8088")]), false),
                false
            ),
            Ok(())
        );
    }

    #[test]
    fn changes_must_be_declared_json() {
        let p = loopback();
        // What a no-cors fetch and a cross-site form can send.
        for bad in [
            "text/plain;charset=UTF-8",
            "application/x-www-form-urlencoded",
            "multipart/form-data; boundary=x",
            "application/jsonx",
            "",
        ] {
            let mut h = headers(&[
                ("host", "127.0.0.1:8088"),
                ("origin", "http://127.0.0.1:8088"),
            ]);
            if !bad.is_empty() {
                h.insert("content-type", bad.parse().unwrap());
            }
            let r = p.check(&facts(&Method::POST, &h, false), false);
            assert!(matches!(r, Err(Refusal::ContentType(_))), "{bad}: {r:?}");
        }
        let h = headers(&[
            ("host", "127.0.0.1:8088"),
            ("origin", "http://127.0.0.1:8088"),
            ("content-type", "Application/JSON; charset=utf-8"),
        ]);
        assert_eq!(p.check(&facts(&Method::POST, &h, false), false), Ok(()));
    }

    #[test]
    fn the_websocket_needs_the_dashboards_own_origin() {
        let p = loopback();
        let get = Method::GET;
        let own = headers(&[
            ("host", "127.0.0.1:8088"),
            ("origin", "http://127.0.0.1:8088"),
        ]);
        assert_eq!(p.check(&facts(&get, &own, true), false), Ok(()));
        let other = headers(&[
            ("host", "127.0.0.1:8088"),
            ("origin", "http://evil.example"),
        ]);
        assert!(matches!(
            p.check(&facts(&get, &other, true), true),
            Err(Refusal::Origin(_))
        ));
        let none = headers(&[("host", "127.0.0.1:8088")]);
        assert!(matches!(
            p.check(&facts(&get, &none, true), true),
            Err(Refusal::Origin(_))
        ));
    }
}
