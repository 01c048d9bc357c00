//! 100 seeded missions at once through 20 % loss both ways, 50 +/- 30 ms delay and 2 s outages
//! every 15 s: at least 99 complete, and none performs a motion twice, lands itself or pairs a
//! reply with the wrong command (`airswarm resilience` checks each run against the drone's truth).

mod common;

#[test]
fn missions_survive_a_bad_link() {
    let json = common::scratch("resilience.json");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_airswarm"))
        .args([
            "resilience",
            "--runs",
            "100",
            "--seed",
            "7",
            "--bind",
            "127.0.42.1",
            "--station",
            "127.0.43.1",
            "--json",
        ])
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let runs: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let runs = runs.as_array().unwrap();
    assert_eq!(runs.len(), 100);
    let ok = runs.iter().filter(|r| r["ok"] == true).count();
    let failures: Vec<&str> = runs.iter().filter_map(|r| r["why"].as_str()).collect();
    assert!(ok >= 99, "{ok}/100:\n{}", failures.join("\n"));
    // Whatever failed did so safely: never a second motion, an auto-landing or a wrong pairing.
    for why in &failures {
        assert!(
            !why.contains("motions performed")
                && !why.contains("landed itself")
                && !why.contains("another command's reply"),
            "{why}"
        );
    }
    // The link really was bad: retries, lost motions sent again, motions finished without a reply.
    let sum = |k: &str| runs.iter().map(|r| r[k].as_u64().unwrap()).sum::<u64>();
    assert!(
        sum("retries") > 50 && sum("lost_motions_resent") > 50 && sum("inferred_completions") > 50,
        "{stdout}"
    );
    let _ = std::fs::remove_file(&json);
}
