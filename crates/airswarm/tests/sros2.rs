//! ROS 2 security (SROS2, DDS Security) against a peer nobody here wrote: Debian's Cyclone DDS
//! 0.10 with its builtin security plugins (PKI-DH, permissions, AES-GCM), as a small C program
//! (tests/peers/sros2) compiled here with Cyclone's `idlc` and `cc`. The station is secured with
//! a keystore made by `airswarm ros keystore`; the peer joins with one of its enclaves, with an
//! enclave of another keystore's CA, or with no security at all, and the simulator's truth says
//! whether anything it sent moved the drone. Everything runs in a network namespace with only
//! `lo` (multicast on).

mod common;

use common::{start_until, truth_in, Net};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_airswarm")
}

fn scratch(name: &str) -> PathBuf {
    let d = common::root()
        .join("target/test-artifacts/sros2")
        .join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The Cyclone DDS peer, compiled from tests/peers/sros2 (its types by `idlc`).
fn build_peer() -> PathBuf {
    let src = common::root().join("tests/peers/sros2");
    let out = scratch("peer");
    let idlc = Command::new("idlc")
        .arg("-o")
        .arg(&out)
        .arg(src.join("ros.idl"))
        .output()
        .expect("idlc (Debian's cyclonedds-tools; scripts/deps installs it)");
    assert!(idlc.status.success(), "idlc: {idlc:?}");
    let exe = out.join("peer");
    let cc = Command::new("cc")
        .args(["-O1", "-Wall", "-I"])
        .arg(&out)
        .arg("-o")
        .arg(&exe)
        .arg(src.join("peer.c"))
        .arg(out.join("ros.c"))
        .arg("-lddsc")
        .output()
        .expect("cc");
    assert!(
        cc.status.success(),
        "compiling the Cyclone DDS peer (cyclonedds-dev): {}",
        String::from_utf8_lossy(&cc.stderr)
    );
    exe
}

/// Runs the peer once in `ns` (with `enclave`, or unauthenticated) and returns its JSON line.
fn peer(net: &Net, ns: &str, exe: &Path, enclave: Option<&Path>, args: &[&str]) -> Value {
    let mut c = net.exec(ns);
    c.arg(exe);
    if let Some(e) = enclave {
        c.arg("--enclave").arg(e);
    }
    let out = c
        .args(args)
        .stderr(Stdio::null())
        .output()
        .expect("run the peer");
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().next().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| panic!("peer {args:?}: {e}: {text:?}"))
}

fn keystore(args: &[&str]) {
    let out = Command::new(bin())
        .args(["ros", "keystore"])
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "ros keystore {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn wait_truth(net: &Net, ns: &str, what: &str, secs: u64, ok: impl Fn(&Value) -> bool) -> Value {
    common::wait_truth_of(0, net, ns, "127.0.0.1:9999", what, secs, ok)
}

fn moved_m(a: &Value, b: &Value) -> f64 {
    ["x_m", "y_m", "z_m"]
        .iter()
        .map(|k| (f(&a[k]) - f(&b[k])).powi(2))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn only_the_keystore_s_enclaves_see_the_swarm_and_only_an_operator_flies_it() {
    let exe = build_peer();
    let dir = scratch("fleet");
    let (ks, other) = (dir.join("keystore"), dir.join("other"));
    let (ks_s, other_s) = (ks.to_str().unwrap(), other.to_str().unwrap());
    keystore(&["create", ks_s]);
    keystore(&["enclave", ks_s, "/airswarm/station"]);
    keystore(&["enclave", ks_s, "/lab/pilot"]);
    keystore(&["enclave", ks_s, "/lab/viewer", "--role", "observer"]);
    // DDS Security derives a participant's GUID from its certificate's subject, and the lower
    // GUID starts the handshake: /lab/p1's sorts above the station's, /lab/p2's below, so
    // each side starts it once (Cyclone's trace says so: validate_remote_identity 4, then 3).
    keystore(&["enclave", ks_s, "/lab/p1"]);
    keystore(&["enclave", ks_s, "/lab/p2"]);
    // Another lab's keystore: a valid enclave, from a CA the station does not trust.
    keystore(&["create", other_s]);
    keystore(&["enclave", other_s, "/lab/pilot"]);
    let pilot = ks.join("enclaves/lab/pilot");
    let viewer = ks.join("enclaves/lab/viewer");
    let foreign = other.join("enclaves/lab/pilot");

    let mut net = Net::new("s2");
    let a = net.host("a");
    common::ip(&["-n", &a, "link", "set", "lo", "multicast", "on"]);
    common::ip(&["-n", &a, "route", "add", "224.0.0.0/4", "dev", "lo"]);
    let mut sim = net.exec(&a);
    sim.args([bin(), "sim", "--drones", "1", "--truth", "127.0.0.1:9999"]);
    let _sim = start_until(sim, "drone 1 listening");
    let config = dir.join("d1.toml");
    std::fs::write(&config, "[station]\nbind = \"127.0.0.1\"\ncommand_port = 8889\n\n[[drone]]\nid = \"d1\"\nname = \"d1\"\naddress = \"127.0.1.1\"\nsdk = \"2.0\"\n").unwrap();
    let mut run = net.exec(&a);
    run.args([
        bin(),
        "run",
        "--no-dashboard",
        "--ros",
        "--ros-interface",
        "lo",
        "--truth",
        "127.0.0.1:9999",
        "--ros-keystore",
        ks_s,
        "--config",
    ])
    .arg(&config)
    .stdin(Stdio::piped());
    let (_run, seen) = common::start_reading(run, "d1: ok");
    assert!(
        seen.iter()
            .any(|l| l.contains("secured as /airswarm/station (SROS2)")),
        "{seen:?}"
    );

    for starter in ["p1", "p2"] {
        let e = ks.join("enclaves/lab").join(starter);
        let r = peer(&net, &a, &exe, Some(&e), &["listen", "d1", "5"]);
        assert!(f(&r["poses"]) > 20.0, "/lab/{starter} reads poses: {r}");
    }
    // The pilot authenticates, reads poses through the encrypted topic and takes off.
    let r = peer(&net, &a, &exe, Some(&pilot), &["listen", "d1", "6"]);
    assert!(f(&r["poses"]) > 20.0, "pilot reads poses: {r}");
    let r = peer(&net, &a, &exe, Some(&pilot), &["call", "/d1/takeoff", "30"]);
    assert_eq!(r["success"], true, "pilot's takeoff: {r}");
    let hover = wait_truth(&net, &a, "take-off", 15, |t| {
        t["flight"] == "Flying" && f(&t["z_m"]) > 0.5
    });

    // An unauthenticated participant and one from another CA see no topic, and their cmd_vel
    // and emergency find no reader or server.
    for (who, enclave) in [("open", None), ("foreign CA", Some(foreign.as_path()))] {
        let r = peer(&net, &a, &exe, enclave, &["topics", "-", "4"]);
        assert_eq!(r["topics"], serde_json::json!([]), "{who} sees topics: {r}");
        let r = peer(&net, &a, &exe, enclave, &["drive", "d1", "3", "0.5"]);
        assert_eq!(r["matched"], 0, "{who}'s cmd_vel matched a reader: {r}");
        let r = peer(&net, &a, &exe, enclave, &["call", "/all/emergency", "4"]);
        assert_eq!(r["answered"], false, "{who}'s emergency was answered: {r}");
    }
    // The observer reads poses; its own DDS refuses it a cmd_vel writer and a service client,
    // as its signed permissions say.
    let r = peer(&net, &a, &exe, Some(&viewer), &["listen", "d1", "5"]);
    assert!(f(&r["poses"]) > 10.0, "observer reads poses: {r}");
    let r = peer(&net, &a, &exe, Some(&viewer), &["drive", "d1", "3", "0.5"]);
    assert!(
        r["writer"].as_str().unwrap_or("").starts_with("refused"),
        "observer's cmd_vel: {r}"
    );
    let r = peer(&net, &a, &exe, Some(&viewer), &["call", "/d1/land", "4"]);
    assert!(
        r["client"].as_str().unwrap_or("").starts_with("refused"),
        "observer's land: {r}"
    );
    let still = truth_in(&net, &a, "127.0.0.1:9999")[0].clone();
    assert_eq!(still["flight"], "Flying", "{still}");
    assert!(
        moved_m(&hover, &still) < 0.15,
        "the drone moved without a pilot: {hover} -> {still}"
    );

    // The pilot's cmd_vel flies it, and its land lands it.
    let r = peer(&net, &a, &exe, Some(&pilot), &["drive", "d1", "5", "0.4"]);
    assert_eq!(r["matched"], 1, "pilot's cmd_vel: {r}");
    let flown = truth_in(&net, &a, "127.0.0.1:9999")[0].clone();
    assert!(
        moved_m(&still, &flown) > 0.3,
        "the pilot's cmd_vel did not move it: {still} -> {flown}"
    );
    let r = peer(&net, &a, &exe, Some(&pilot), &["call", "/d1/land", "30"]);
    assert_eq!(r["success"], true, "pilot's land: {r}");
    wait_truth(&net, &a, "landing", 15, |t| t["flight"] == "Landed");
}

/// Runs `airswarm run` with `args` (no drone need answer: it must refuse first) and returns
/// its exit success and standard error.
fn run_refused(config: &Path, args: &[&str], env: &[(&str, &str)]) -> (bool, String) {
    let mut c = Command::new(bin());
    c.args([
        "run",
        "--no-dashboard",
        "--ros",
        "--ros-interface",
        "lo",
        "--config",
    ])
    .arg(config)
    .args(args)
    .stdin(Stdio::null());
    for k in [
        "ROS_SECURITY_ENABLE",
        "ROS_SECURITY_STRATEGY",
        "ROS_SECURITY_KEYSTORE",
        "ROS_SECURITY_ENCLAVE_OVERRIDE",
    ] {
        c.env_remove(k);
    }
    for (k, v) in env {
        c.env(k, v);
    }
    let out = c.output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_station_whose_keystore_cannot_be_used_refuses_to_start_and_says_why() {
    let dir = scratch("refused");
    let config = dir.join("d1.toml");
    std::fs::write(&config, "[station]\nbind = \"127.0.0.1\"\ncommand_port = 8889\n\n[[drone]]\nid = \"d1\"\nname = \"d1\"\naddress = \"127.0.1.1\"\nsdk = \"2.0\"\n").unwrap();
    let ks = dir.join("keystore");
    let ks_s = ks.to_str().unwrap();

    let (ok, err) = run_refused(&config, &["--ros-keystore", ks_s], &[]);
    assert!(!ok && err.contains("is not an SROS2 keystore"), "{err}");

    keystore(&["create", ks_s]);
    let (ok, err) = run_refused(&config, &["--ros-keystore", ks_s], &[]);
    assert!(
        !ok && err.contains("has no enclave /airswarm/station"),
        "{err}"
    );

    keystore(&["enclave", ks_s, "/airswarm/station"]);
    // The enclave's certificate replaced by an expired one from the same CA, for the same key.
    let enclave = ks.join("enclaves/airswarm/station");
    write_expired_certificate(&ks, &enclave);
    let (ok, err) = run_refused(&config, &["--ros-keystore", ks_s], &[]);
    assert!(!ok && err.contains("is not valid now"), "{err}");

    // rcl's enforcing strategy without a keystore refuses too; it never runs open.
    let (ok, err) = run_refused(
        &config,
        &[],
        &[
            ("ROS_SECURITY_ENABLE", "true"),
            ("ROS_SECURITY_STRATEGY", "Enforce"),
        ],
    );
    assert!(
        !ok && err.contains("ROS_SECURITY_KEYSTORE is not set"),
        "{err}"
    );
}

/// Overwrites `enclave`'s cert.pem with one valid only in 2020, issued by `keystore`'s CA.
fn write_expired_certificate(keystore: &Path, enclave: &Path) {
    use openssl::asn1::Asn1Time;
    use openssl::hash::MessageDigest;
    use openssl::pkey::PKey;
    use openssl::x509::X509;
    let ca_key =
        PKey::private_key_from_pem(&std::fs::read(keystore.join("private/ca.key.pem")).unwrap())
            .unwrap();
    let ca = X509::from_pem(&std::fs::read(keystore.join("public/ca.cert.pem")).unwrap()).unwrap();
    let old = X509::from_pem(&std::fs::read(enclave.join("cert.pem")).unwrap()).unwrap();
    let mut b = X509::builder().unwrap();
    b.set_version(2).unwrap();
    b.set_subject_name(old.subject_name()).unwrap();
    b.set_issuer_name(ca.subject_name()).unwrap();
    b.set_pubkey(&old.public_key().unwrap()).unwrap();
    b.set_not_before(&Asn1Time::from_unix(1_577_836_800).unwrap())
        .unwrap();
    b.set_not_after(&Asn1Time::from_unix(1_609_372_800).unwrap())
        .unwrap();
    b.sign(&ca_key, MessageDigest::sha256()).unwrap();
    std::fs::write(enclave.join("cert.pem"), b.build().to_pem().unwrap()).unwrap();
}
