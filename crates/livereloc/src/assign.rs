//! Which worker relocalizes which drone, and which one stands by for it: by capacity, sticky,
//! and away from a worker that is too busy to keep up.
//!
//! Each drone has a primary worker, which decodes and relocalizes its video, and, where there
//! are two workers or more, a standby, which subscribes to the video and keeps the units since
//! the last keyframe without decoding them. A drone whose primary is gone goes to its standby,
//! which decodes what it kept at once and relocalizes the newest picture: no discovery and no
//! wait for the next keyframe between a lost worker and the next pose. Only a drone with
//! neither goes to the live worker with the most room (the fewest drones per thread after
//! taking it).
//!
//! A drone stays where it is while its worker lives. At most one drone moves per call to even
//! the load: from the worker with the most drones per thread to the one with the fewest, when
//! that lowers the larger share and the receiver would stay under [`ROOMY`] with one drone
//! more; or from a worker busier than [`BUSY`] to the least busy one (a slow or loaded host
//! shows as a busy one: its threads take longer over each picture), when that one would stay
//! under [`BUSY`]. A worker's busy share with one drone more is its share scaled by its drones.
//! A worker that was over [`BUSY`] lately ([`WorkerLoad::strained`]) is given no drone by
//! either rule: a host held to a CPU quota looks idle just below its limit and saturated just
//! above it, so its busy share does not scale (seen: one drone handed to and fro every call).
//! A move
//! swaps a drone's primary and standby when the receiving worker already stands by for it;
//! otherwise it makes the receiving worker the standby of one of the giver's drones, and that
//! drone moves on a later call, once the standby holds its video. The dispatcher calls again
//! only once the last change has been measured.

use crate::wire::Assignment;

/// A worker busier than this (the share of its threads' time spent solving) sheds a drone.
pub const BUSY: f64 = 0.85;
/// Drones move to even the count only to a worker that would stay under this busy share.
pub const ROOMY: f64 = 0.6;

/// What the station knows of one live worker.
#[derive(Debug, Clone, PartialEq)]
pub struct WorkerLoad {
    /// Its name.
    pub name: String,
    /// Its threads (relocalizations at once).
    pub threads: usize,
    /// Its measured busy share (0 to 1), over its last report.
    pub busy: f64,
    /// It was busier than [`BUSY`] lately: it takes no drone to even the load.
    pub strained: bool,
}

/// Every drone's primary worker and standby.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Plan {
    /// Drone → the worker that relocalizes it.
    pub primary: Assignment,
    /// Drone → the worker that stands by for it.
    pub standby: Assignment,
}

fn share(count: usize, threads: usize) -> f64 {
    count as f64 / threads.max(1) as f64
}

fn count(a: &Assignment, w: &str) -> usize {
    a.values().filter(|v| *v == w).count()
}

/// The next plan for `drones` on the live `workers`, from the `current` one (what ran on
/// workers not among `workers` is given again); `rebalance` allows the one change that evens
/// the load. A drone has no primary only when there is no worker at all, and no standby when
/// there is one worker.
pub fn plan(drones: &[String], workers: &[WorkerLoad], current: &Plan, rebalance: bool) -> Plan {
    let live = |w: &str| workers.iter().any(|l| l.name == w);
    let mut next = Plan::default();
    for d in drones {
        let kept = current.primary.get(d).filter(|w| live(w));
        let promoted = current.standby.get(d).filter(|w| live(w));
        if let Some(w) = kept.or(promoted) {
            next.primary.insert(d.clone(), w.clone());
        }
    }
    for d in drones {
        if next.primary.contains_key(d) {
            continue;
        }
        let roomiest = workers.iter().min_by(|a, b| {
            let sa = share(count(&next.primary, &a.name) + 1, a.threads);
            let sb = share(count(&next.primary, &b.name) + 1, b.threads);
            sa.total_cmp(&sb).then_with(|| a.name.cmp(&b.name))
        });
        if let Some(w) = roomiest {
            next.primary.insert(d.clone(), w.name.clone());
        }
    }
    if rebalance && workers.len() > 1 {
        if let Some((from, to)) = one_move(workers, &next.primary) {
            let theirs: Vec<String> = next
                .primary
                .iter()
                .filter(|(_, w)| **w == from)
                .map(|(d, _)| d.clone())
                .collect();
            let ready = theirs
                .iter()
                .rev()
                .find(|d| current.standby.get(*d) == Some(&to));
            match ready {
                Some(d) => {
                    next.primary.insert(d.clone(), to);
                    next.standby.insert(d.clone(), from);
                }
                // The giver's last drone in id order: any would do, this one is stable.
                None => {
                    if let Some(d) = theirs.last() {
                        next.standby.insert(d.clone(), to);
                    }
                }
            }
        }
    }
    for d in drones {
        let Some(p) = next.primary.get(d).cloned() else {
            continue;
        };
        if next.standby.get(d).is_some_and(|s| *s != p && live(s)) {
            continue;
        }
        let kept = current
            .standby
            .get(d)
            .filter(|s| **s != p && live(s))
            .cloned();
        let chosen = kept.or_else(|| {
            workers
                .iter()
                .filter(|w| w.name != p)
                .min_by(|a, b| {
                    let sa = share(count(&next.standby, &a.name), a.threads);
                    let sb = share(count(&next.standby, &b.name), b.threads);
                    sa.total_cmp(&sb).then_with(|| a.name.cmp(&b.name))
                })
                .map(|w| w.name.clone())
        });
        match chosen {
            Some(s) => {
                next.standby.insert(d.clone(), s);
            }
            None => {
                next.standby.remove(d);
            }
        }
    }
    next
}

/// The one move that evens the load, if any: (from, to).
fn one_move(workers: &[WorkerLoad], a: &Assignment) -> Option<(String, String)> {
    // How busy a worker would be with one drone more.
    let with_one_more = |w: &WorkerLoad| match count(a, &w.name) {
        0 => w.busy,
        n => w.busy * (n + 1) as f64 / n as f64,
    };
    let by_share = |w: &&WorkerLoad| share(count(a, &w.name), w.threads);
    let fullest = workers
        .iter()
        .max_by(|x, y| by_share(x).total_cmp(&by_share(y)))?;
    let emptiest = workers.iter().min_by(|x, y| {
        share(count(a, &x.name) + 1, x.threads).total_cmp(&share(count(a, &y.name) + 1, y.threads))
    })?;
    let after = share(count(a, &emptiest.name) + 1, emptiest.threads);
    if fullest.name != emptiest.name
        && after < by_share(&fullest)
        && count(a, &fullest.name) > 1
        && with_one_more(emptiest) < ROOMY
        && !emptiest.strained
    {
        return Some((fullest.name.clone(), emptiest.name.clone()));
    }
    let busiest = workers
        .iter()
        .filter(|w| count(a, &w.name) > 0)
        .max_by(|x, y| x.busy.total_cmp(&y.busy))?;
    let idlest = workers.iter().min_by(|x, y| x.busy.total_cmp(&y.busy))?;
    let idle_enough = with_one_more(idlest) < BUSY && !idlest.strained;
    (busiest.busy > BUSY && idle_enough && busiest.name != idlest.name)
        .then(|| (busiest.name.clone(), idlest.name.clone()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn w(name: &str, threads: usize, busy: f64) -> WorkerLoad {
        WorkerLoad {
            name: name.into(),
            threads,
            busy,
            strained: false,
        }
    }

    fn drones(n: usize) -> Vec<String> {
        (1..=n).map(|k| format!("d{k}")).collect()
    }

    fn on(p: &Plan, worker: &str) -> usize {
        count(&p.primary, worker)
    }

    #[test]
    fn drones_spread_by_threads_each_with_a_standby_elsewhere() {
        let p = plan(
            &drones(6),
            &[w("a", 1, 0.0), w("b", 2, 0.0)],
            &Plan::default(),
            false,
        );
        assert_eq!((on(&p, "a"), on(&p, "b")), (2, 4));
        for d in drones(6) {
            assert_ne!(p.primary[&d], p.standby[&d], "{d}");
        }
        let alone = plan(&drones(2), &[w("a", 1, 0.0)], &Plan::default(), true);
        assert_eq!(on(&alone, "a"), 2);
        assert!(alone.standby.is_empty());
        assert!(plan(&drones(2), &[], &Plan::default(), true)
            .primary
            .is_empty());
    }

    #[test]
    fn a_lost_workers_drones_go_to_their_standbys_and_the_others_stay() {
        let three = [w("a", 1, 0.3), w("b", 1, 0.3), w("c", 1, 0.3)];
        let first = plan(&drones(6), &three, &Plan::default(), false);
        let left = plan(&drones(6), &three[1..], &first, true);
        for d in drones(6) {
            if first.primary[&d] == "a" {
                assert_eq!(
                    left.primary[&d], first.standby[&d],
                    "{d} went to its standby"
                );
            } else {
                assert_eq!(left.primary[&d], first.primary[&d], "{d} stayed");
            }
            assert_ne!(left.standby[&d], "a");
            assert_ne!(left.standby[&d], left.primary[&d]);
        }
    }

    #[test]
    fn a_busy_worker_sheds_a_drone_through_its_standby() {
        let p = plan(
            &drones(6),
            &[w("a", 1, 0.2), w("b", 1, 0.2)],
            &Plan::default(),
            false,
        );
        let loaded = [w("a", 1, 0.97), w("b", 1, 0.4)];
        let next = plan(&drones(6), &loaded, &p, true);
        // Two workers: b already stands by for every drone of a, so one swaps at once.
        assert_eq!((on(&next, "a"), on(&next, "b")), (2, 4));
        let moved: Vec<_> = drones(6)
            .into_iter()
            .filter(|d| p.primary[d] != next.primary[d])
            .collect();
        assert_eq!(moved.len(), 1);
        assert_eq!(next.standby[&moved[0]], "a");
        // Without leave to rebalance nothing moves.
        assert_eq!(plan(&drones(6), &loaded, &next, false), next);
        // Both busy: nowhere to go.
        let both_busy = [w("a", 1, 0.97), w("b", 1, 0.9)];
        assert_eq!(plan(&drones(6), &both_busy, &next, true), next);
        // Having shed one, the slow worker is not handed it back to even the count, not even
        // when it looks idle.
        let after = [w("a", 1, 0.62), w("b", 1, 0.55)];
        assert_eq!(plan(&drones(6), &after, &next, true), next);
        let looks_idle = [
            WorkerLoad {
                strained: true,
                ..w("a", 1, 0.2)
            },
            w("b", 1, 0.55),
        ];
        assert_eq!(plan(&drones(6), &looks_idle, &next, true), next);
    }

    #[test]
    fn a_new_worker_stands_by_first_then_takes_its_share() {
        let mut p = plan(&drones(6), &[w("a", 1, 0.5)], &Plan::default(), false);
        let joined = [w("a", 1, 0.5), w("c", 1, 0.0)];
        // It stands by for every drone at once, then takes one per call.
        p = plan(&drones(6), &joined, &p, false);
        assert!(drones(6).iter().all(|d| p.standby[d] == "c"));
        for _ in 0..5 {
            p = plan(&drones(6), &joined, &p, true);
        }
        assert_eq!((on(&p, "a"), on(&p, "c")), (3, 3));
        for d in drones(6) {
            assert_ne!(p.primary[&d], p.standby[&d]);
        }
    }
}
