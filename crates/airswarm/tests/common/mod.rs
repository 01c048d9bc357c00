//! Test hosts in network namespaces that the test creates and removes: real interfaces, real
//! addresses, nothing outside the namespaces. Needs root and iproute2; without them the test fails
//! with a message, it never skips.

#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The project's root (see [`testdata::project_root`]).
pub fn root() -> PathBuf {
    testdata::project_root()
}

/// A place for a test's files under `target/test-artifacts/scratch` (not the system's temporary
/// folder, which the tests used to fill): `name` is unique per test, and a run replaces what the
/// last run left, so the files of a failed test stay to look at until it runs again.
pub fn scratch(name: &str) -> PathBuf {
    let dir = root().join("target/test-artifacts/scratch");
    std::fs::create_dir_all(&dir).expect("creating target/test-artifacts/scratch");
    let p = dir.join(name);
    let _ = std::fs::remove_dir_all(&p);
    let _ = std::fs::remove_file(&p);
    p
}

/// Runs `cmd` and returns its stdout; fails the test with its output unless it succeeds.
pub fn run_ok(cmd: &mut Command) -> String {
    let out = cmd.output().expect("run airswarm");
    assert!(
        out.status.success(),
        "{cmd:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// [`run_ok`], its stdout parsed as JSON.
pub fn json_of(cmd: &mut Command) -> serde_json::Value {
    serde_json::from_str(&run_ok(cmd)).unwrap()
}

/// The peers' Python (see [`testdata::peer_python`]).
pub fn python() -> PathBuf {
    testdata::peer_python()
}

pub fn ip(args: &[&str]) {
    let out = Command::new("ip")
        .args(args)
        .output()
        .expect("iproute2's `ip` must be installed");
    assert!(
        out.status.success(),
        "`ip {}` failed (network namespaces need root): {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A set of namespaces, deleted (with their veth pairs) when dropped.
pub struct Net {
    tag: String,
    names: Vec<String>,
    links: usize,
}

impl Net {
    pub fn new(tag: &str) -> Net {
        Net {
            tag: format!("{tag}{}", std::process::id() % 100_000),
            names: Vec::new(),
            links: 0,
        }
    }

    /// Adds a namespace with loopback up; returns its name.
    pub fn host(&mut self, name: &str) -> String {
        let ns = format!("as-{}-{name}", self.tag);
        ip(&["netns", "add", &ns]);
        self.names.push(ns.clone());
        ip(&["-n", &ns, "link", "set", "lo", "up"]);
        ns
    }

    /// Joins two namespaces with a veth pair, giving each end the addresses listed (CIDR).
    pub fn link(&mut self, a: &str, a_addrs: &[&str], b: &str, b_addrs: &[&str]) {
        self.links += 1;
        let (va, vb) = (
            format!("va{}{}", self.tag, self.links),
            format!("vb{}{}", self.tag, self.links),
        );
        ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb]);
        for (ns, dev, addrs) in [(a, &va, a_addrs), (b, &vb, b_addrs)] {
            ip(&["link", "set", dev, "netns", ns]);
            for addr in addrs {
                ip(&["-n", ns, "addr", "add", addr, "dev", dev]);
            }
            ip(&["-n", ns, "link", "set", dev, "up"]);
        }
    }

    /// A switch: a namespace with a bridge, each of `hosts` (namespace, address in CIDR)
    /// joined to it by a veth pair, multicast routed out of that interface (DDS discovery).
    /// Returns each host's interface name, in order.
    pub fn switch(&mut self, hosts: &[(&str, &str)]) -> Vec<String> {
        let sw = self.host("sw");
        ip(&["-n", &sw, "link", "add", "br0", "type", "bridge"]);
        ip(&["-n", &sw, "link", "set", "br0", "up"]);
        let mut names = Vec::new();
        for (ns, addr) in hosts {
            self.link(ns, &[addr], &sw, &[]);
            let (va, vb) = (
                format!("va{}{}", self.tag, self.links),
                format!("vb{}{}", self.tag, self.links),
            );
            ip(&["-n", &sw, "link", "set", &vb, "master", "br0"]);
            ip(&["-n", ns, "route", "add", "224.0.0.0/4", "dev", &va]);
            names.push(va);
        }
        names
    }

    pub fn exec(&self, ns: &str) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns]);
        c
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        for ns in &self.names {
            let _ = Command::new("ip").args(["netns", "del", ns]).status();
        }
    }
}

/// A child process killed when dropped.
pub struct Proc(pub Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `cmd` with piped stdout and waits for a line starting with `ready`.
pub fn start_until(cmd: Command, ready: &str) -> Proc {
    start_reading(cmd, ready).0
}

/// As [`start_until`], also returning every line printed up to `ready`'s. Gives up after 15 s
/// even if the process goes silent.
pub fn start_reading(mut cmd: Command, ready: &str) -> (Proc, Vec<String>) {
    let mut child = cmd
        .stdout(Stdio::piped())
        .spawn()
        .expect("start a test process");
    let out = child.stdout.take().expect("stdout");
    // A reader thread, so that a silent process cannot block the deadline; it keeps draining
    // afterwards so the child never blocks on a full pipe.
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(out).lines() {
            let Ok(l) = l else { break };
            let _ = tx.send(l);
        }
    });
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut seen = Vec::new();
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        match rx.recv_timeout(left) {
            Ok(l) => {
                let done = l.starts_with(ready);
                seen.push(l);
                if done {
                    return (Proc(child), seen);
                }
            }
            Err(_) => break,
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    panic!("a test process did not print {ready:?}; it printed {seen:?}");
}

/// Runs the system's `python3 -c code` inside namespace `ns` (`what` names it in a failure)
/// and returns its standard output.
pub fn python_in(net: &Net, ns: &str, code: &str, what: &str) -> Vec<u8> {
    let out = net
        .exec(ns)
        .args(["python3", "-c", code])
        .output()
        .unwrap_or_else(|e| panic!("python3 for {what}: {e}"));
    assert!(
        out.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

/// Asks a simulator's truth endpoint (inside namespace `ns`) for every drone's truth.
pub fn truth_in(net: &Net, ns: &str, addr: &str) -> serde_json::Value {
    let (host, port) = addr.rsplit_once(':').expect("host:port");
    let code = format!(
        "import socket,sys\ns=socket.socket(socket.AF_INET,socket.SOCK_DGRAM)\ns.settimeout(2)\ns.sendto(b'?',('{host}',{port}))\nsys.stdout.write(s.recv(65536).decode())"
    );
    serde_json::from_slice(&python_in(net, ns, &code, "the truth query")).expect("truth JSON")
}

/// Polls the truth endpoint `addr` in `ns` until drone `k`'s truth (0: the first) satisfies
/// `ok`, and returns it; fails after `secs`, showing the last one, with `what` naming the wait.
pub fn wait_truth_of(
    k: usize,
    net: &Net,
    ns: &str,
    addr: &str,
    what: &str,
    secs: u64,
    ok: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let deadline = Instant::now() + Duration::from_secs(secs);
    loop {
        let t = truth_in(net, ns, addr)[k].clone();
        if ok(&t) {
            return t;
        }
        assert!(
            Instant::now() < deadline,
            "{what}: not within {secs} s: {t}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
}
