//! 100 seeded missions at once through 20 % loss both ways, 50 +/- 30 ms delay and 2 s outages
//! every 15 s, through the library (`harness::resilience`, which checks each run against the
//! drone's truth): at least 99 complete, and none performs a motion twice, lands itself or
//! pairs a reply with the wrong command.

use airswarm_harness::resilience::{run, table, ResilienceOptions};
use std::sync::Arc;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn missions_survive_a_bad_link() {
    let o = ResilienceOptions {
        runs: 100,
        seed: 7,
        link: faults::FaultProfile {
            loss: 0.2,
            delay_ms: 50.0,
            jitter_ms: 30.0,
            outage_s: 2.0,
            outage_every_s: Some(15.0),
            ..Default::default()
        },
        bind: "127.0.42.1".parse().unwrap(),
        station: "127.0.43.1".parse().unwrap(),
    };
    let results = run(&o, Arc::new(|| {})).await.expect("the missions");
    let text = table(&results);
    let runs = serde_json::to_value(&results).unwrap();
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
        "{text}"
    );
}
