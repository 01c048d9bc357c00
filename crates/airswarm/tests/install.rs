//! The install step against a fresh machine: `scripts/deps`, run against the package list of a
//! new machine of the project's kind (tests/data/fresh-machine), must install every Debian
//! package the build and the tests need that such a machine lacks, and every crate that binds a
//! system library and every program the tests run must be covered by the list in `scripts/deps`.

mod common;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct Package {
    name: String,
    test_only: bool,
    needed_by: Vec<String>,
}

fn packages() -> Vec<Package> {
    let text = std::fs::read_to_string(root().join("scripts/deps")).unwrap();
    // The list is the here-document of `packages()`.
    let (_, list) = text
        .split_once("<<'PACKAGES'\n")
        .expect("scripts/deps lists its packages");
    let (list, _) = list.split_once("\nPACKAGES\n").expect("the list ends");
    list.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split_whitespace().collect();
            assert!(matches!(f[1], "build" | "test"), "scripts/deps: {l}");
            let needed_by = f[2..]
                .iter()
                .take_while(|w| w.starts_with("crate:") || w.starts_with("command:"))
                .map(|w| w.to_string())
                .collect::<Vec<_>>();
            assert!(
                !needed_by.is_empty(),
                "scripts/deps: {l} says nothing needs it"
            );
            Package {
                name: f[0].to_string(),
                test_only: f[1] == "test",
                needed_by,
            }
        })
        .collect()
}

/// The Debian packages of a new machine and what they provide.
fn fresh() -> (BTreeSet<String>, BTreeMap<String, String>) {
    let dir = root().join("tests/data/fresh-machine");
    let names = std::fs::read_to_string(dir.join("installed-rust.txt")).unwrap();
    let names: BTreeSet<String> = names
        .lines()
        .filter_map(|l| l.strip_prefix("apt\t"))
        .map(|l| l.split(['\t', ':']).next().unwrap().to_string())
        .collect();
    assert!(names.len() > 500 && names.contains("libclang-cpp14") && names.contains("nodejs"));
    let provides = std::fs::read_to_string(dir.join("provides.tsv")).unwrap();
    let provides = provides
        .lines()
        .filter_map(|l| l.split_once('\t'))
        .map(|(a, b)| (a.to_string(), b.to_string()))
        .collect();
    (names, provides)
}

/// A PATH folder whose `dpkg-query` answers as the fresh machine's dpkg would, and whose
/// `apt-get` and `id` record the install instead of doing it.
fn fake_machine(dir: &Path) {
    let (names, provides) = fresh();
    let mut status = String::new();
    for n in &names {
        status.push_str(&format!(
            "ii \t{n}\t{}\n",
            provides.get(n).map_or("", |p| p.as_str())
        ));
    }
    std::fs::write(dir.join("status"), status).unwrap();
    let script = |name: &str, body: &str| {
        let p = dir.join(name);
        std::fs::write(&p, format!("#!/bin/sh\n{body}\n")).unwrap();
        let mut perm = std::fs::metadata(&p).unwrap().permissions();
        std::os::unix::fs::PermissionsExt::set_mode(&mut perm, 0o755);
        std::fs::set_permissions(&p, perm).unwrap();
    };
    script(
        "dpkg-query",
        &format!("cat '{}'", dir.join("status").display()),
    );
    script(
        "apt-get",
        &format!("echo \"$@\" >> '{}'", dir.join("apt-get.log").display()),
    );
    script("id", "echo 0");
}

fn deps(fake: &Path, stage: &str, args: &[&str]) -> std::process::Output {
    let path = format!("{}:{}", fake.display(), std::env::var("PATH").unwrap());
    let out = Command::new(root().join("scripts/deps"))
        .args(args)
        .env("PATH", path)
        .env("AIRSWARM_DEPS", stage)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "scripts/deps {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

#[test]
fn deps_installs_what_a_fresh_machine_lacks() {
    let dir = common::scratch("install");
    std::fs::create_dir_all(&dir).unwrap();
    fake_machine(&dir);
    let (fresh, provides) = fresh();
    let provided: BTreeSet<&str> = provides
        .values()
        .flat_map(|p| p.split(", "))
        .map(|p| p.split(' ').next().unwrap())
        .collect();
    for (stage, with_tests) in [("build", false), ("test", true)] {
        let expected: Vec<String> = packages()
            .into_iter()
            .filter(|p| with_tests || !p.test_only)
            .filter(|p| !fresh.contains(&p.name) && !provided.contains(p.name.as_str()))
            .map(|p| p.name)
            .collect();
        let printed = String::from_utf8(deps(&dir, stage, &["--print"]).stdout).unwrap();
        assert_eq!(printed.lines().collect::<Vec<_>>(), expected, "{stage}");
        // A fresh machine has libclang-cpp14 (not libclang): the bug that stopped every fresh
        // build.
        for must in ["libclang-dev", "libavcodec-dev"] {
            assert!(expected.iter().any(|p| p == must), "{stage}: {must}");
        }
        // nodesource's nodejs provides npm: installing Debian's npm would fight it.
        assert!(!expected
            .iter()
            .any(|p| p == "npm" || p == "nodejs" || p == "pkg-config"));
        assert_eq!(expected.iter().any(|p| p == "chromium"), with_tests);

        let _ = std::fs::remove_file(dir.join("apt-get.log"));
        deps(&dir, stage, &[]);
        let log = std::fs::read_to_string(dir.join("apt-get.log")).unwrap();
        let install = log
            .lines()
            .find(|l| l.contains("install"))
            .expect("apt-get install");
        let named: Vec<&str> = install
            .split_whitespace()
            .filter(|w| !w.starts_with('-') && *w != "install")
            .collect();
        assert_eq!(named, expected, "{stage}: {install}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_system_library_crate_has_its_packages() {
    let lock = std::fs::read_to_string(root().join("Cargo.lock")).unwrap();
    let crates: BTreeSet<&str> = lock
        .lines()
        .filter_map(|l| l.strip_prefix("name = \""))
        .map(|l| l.trim_end_matches('"'))
        .collect();
    // Crates named -sys that link nothing on Linux (they bind the kernel, Windows, macOS, the
    // browser or Fuchsia, none of which is a Debian package to install).
    let not_linux_libraries = [
        "linux-raw-sys",
        "windows-sys",
        "js-sys",
        "kernel32-sys",
        "ws2_32-sys",
        "core-foundation-sys",
        "fuchsia-zircon-sys",
        // These compile the C library they carry (MCAP's zstd and lz4 chunks): no package.
        "zstd-sys",
        "lz4-sys",
        // PKCS#11 bindings (RustDDS's security, for keys in an HSM): the module is loaded at
        // run time if one is named, nothing is linked.
        "cryptoki-sys",
    ];
    let covered: BTreeSet<String> = packages()
        .into_iter()
        .filter(|p| !p.test_only)
        .flat_map(|p| p.needed_by)
        .filter_map(|w| w.strip_prefix("crate:").map(str::to_string))
        .collect();
    for c in &crates {
        let binds = c.ends_with("-sys");
        if binds && !not_linux_libraries.contains(c) {
            assert!(
                covered.contains(*c),
                "{c} binds a system library: name its Debian packages in scripts/deps"
            );
        }
    }
    for c in &covered {
        assert!(
            crates.contains(c.as_str()),
            "scripts/deps names crate:{c}, which Cargo.lock no longer has"
        );
    }
}

#[test]
fn every_program_the_tests_run_has_its_package() {
    let covered: BTreeSet<String> = packages()
        .into_iter()
        .flat_map(|p| p.needed_by)
        .filter_map(|w| w.strip_prefix("command:").map(str::to_string))
        .collect();
    let mut run = BTreeSet::new();
    let mut files = Vec::new();
    for dir in [
        "crates/airswarm/tests",
        "crates/airswarm/tests/common",
        "tests/peers",
        "scripts",
    ] {
        for e in std::fs::read_dir(root().join(dir)).unwrap() {
            let p = e.unwrap().path();
            // This file names the patterns it looks for.
            if p.is_file() && !p.ends_with("install.rs") {
                files.push(p);
            }
        }
    }
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        for (i, _) in text.match_indices("Command::new(\"") {
            let name = text[i + 14..].split('"').next().unwrap();
            run.insert(name.to_string());
        }
        for (i, _) in text.match_indices("\"/usr/bin/") {
            run.insert(text[i + 10..].split('"').next().unwrap().to_string());
        }
        // The scripts' own programs: the first word of each line that calls one.
        if f.parent().unwrap().ends_with("scripts") {
            for w in ["npm", "node", "ffmpeg", "chromium"] {
                if text.lines().any(|l| {
                    !l.trim_start().starts_with('#') && l.split_whitespace().any(|t| t == w)
                }) {
                    run.insert(w.to_string());
                }
            }
        }
    }
    assert!(
        run.contains("ffmpeg")
            && run.contains("ip")
            && run.contains("chromium")
            && run.contains("npm"),
        "{run:?}"
    );
    for name in &run {
        assert!(
            covered.contains(name),
            "the tests run {name}: name its Debian package in scripts/deps (command:{name})"
        );
    }
}
