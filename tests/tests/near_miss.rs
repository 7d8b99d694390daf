//! Near misses and separation through real processes, in lockstep: the plant flags vehicles
//! closer than `controller.d_min`, the monitor records a `near_miss` naming both UAVs, and the
//! summary's least distances match a brute-force recomputation from the record's positions.
//!
//! The case is one no controller can avoid: four UAVs on the circle, and at 20 s a 1 s wind gust
//! of 10 m/s² throws UAV 0 at UAV 2 faster than any horizon can brake. (A crashed agent's
//! hovering vehicle used to be the case, until the survivors learnt to keep clear of it:
//! tests/tests/separation.rs.)

use std::time::Duration;

use encircle_tests::{
    faults_of, json_summary, read_messages, read_record, run_encircle, text, unique_run_id,
    FaultEvent, RecordData, Scratch, Summary, UavRef,
};

/// `msg::flags::NEAR_MISS`, as the record's states carry it.
const NEAR_MISS: u64 = 1 << 6;
const D_MIN: f64 = 0.8;
/// The gust of the timeline, s, and the UAV it pushes.
const GUST_AT: f64 = 20.0;
const PUSHED: u32 = 0;

const SCENARIO: &str = "name = \"gust-near-miss\"\n[swarm]\nn = 4\ngamma = 0.2\n[plant]\n\
    initial = [[2.0, 0.3], [-0.4, 1.9], [-2.2, -0.5], [0.6, -1.7]]\n\
    [timing]\nmode = \"lockstep\"\nduration = 30.0\n\
    [[fault]]\nat = 20.0\nduration = 1.0\nuav = 0\nkind = \"wind_gust\"\nforce = [10.0, 0.0]\n\
    profile = \"one_minus_cos\"\n";

/// Flies [`SCENARIO`] with `set`; returns the summary, the record and its `/fault` messages.
fn fly(tag: &str, set: &[&str]) -> (Summary, RecordData, Vec<FaultEvent>) {
    let scratch = Scratch::new(tag);
    let record = scratch.path("run.mcap");
    let scenario = scratch.path("gust.toml");
    std::fs::write(&scenario, SCENARIO).unwrap();
    let mut args = vec![
        "run".to_string(),
        scenario.to_string_lossy().into_owned(),
        "--json".into(),
        "--quiet".into(),
        "--record".into(),
        record.to_string_lossy().into_owned(),
    ];
    for s in set {
        args.extend(["--set".into(), s.to_string()]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = run_encircle(&unique_run_id(tag), &args, Duration::from_secs(600));
    assert!(out.status.success(), "{}", text(&out));
    let (msgs, whole) = read_messages(&record);
    assert!(whole, "the record is complete");
    let faults = faults_of(&msgs).cloned().collect();
    (json_summary(&out), read_record(&record), faults)
}

fn distance(data: &RecordData, i: usize, j: usize, k: usize) -> f64 {
    let (a, b) = (&data.states[i][k], &data.states[j][k]);
    (a.x - b.x).hypot(a.y - b.y)
}

type Least = (f64, usize, usize);

/// Per UAV (least distance, its sample index, the other UAV), and the swarm's (distance,
/// index, pair), by comparing every pair at every tick.
fn brute_force(data: &RecordData) -> (Vec<Least>, (f64, usize, [usize; 2])) {
    let n = data.states.len();
    let mut per = vec![(f64::INFINITY, 0, 0); n];
    let mut swarm = (f64::INFINITY, 0, [0, 0]);
    for k in 0..data.states[0].len() {
        for (i, least) in per.iter_mut().enumerate() {
            for j in (0..n).filter(|&j| j != i) {
                let d = distance(data, i, j, k);
                if d < least.0 {
                    *least = (d, k, j);
                }
                if d < swarm.0 {
                    swarm = (d, k, [i.min(j), i.max(j)]);
                }
            }
        }
    }
    (per, swarm)
}

/// Every near miss names a UAV and the other one of its pair, with their distance as recorded,
/// when it begins: below d_min at its tick, not the tick before; its partner is flagged too and
/// has the mirror event.
fn check_events(data: &RecordData, near: &[&FaultEvent]) {
    for e in near {
        let UavRef::One(i) = e.uav else {
            panic!("a near miss of one UAV: {e:?}")
        };
        let j = e.other.unwrap_or_else(|| panic!("the other UAV: {e:?}"));
        assert!(i != j && (i == PUSHED || j == PUSHED), "{e:?}");
        let d = e.distance_m.expect("the distance");
        let k = e.tick.expect("its tick") as usize;
        assert_eq!(data.states[0][k].tick as usize, k);
        assert!((e.t - data.states[0][k].t).abs() < 1e-9, "{e:?}");
        assert!(e.t > GUST_AT, "only after the gust: {e:?}");
        let (i, j) = (i as usize, j as usize);
        assert!((distance(data, i, j, k) - d).abs() < 1e-12, "{e:?}");
        assert!(d < D_MIN && distance(data, i, j, k - 1) >= D_MIN, "{e:?}");
        let flagged = |u: usize, k: usize| data.states[u][k].flags & NEAR_MISS != 0;
        assert!(
            flagged(i, k) && !flagged(i, k - 1) && flagged(j, k),
            "{e:?}"
        );
        let mirror = |f: &FaultEvent| {
            f.uav == UavRef::One(j as u32) && f.other == Some(i as u32) && f.tick == e.tick
        };
        assert!(near.iter().any(|f| mirror(f)), "the mirror of {e:?}");
    }
}

/// The summary: each UAV's least distance, when and to whom, and the swarm's, as the brute force
/// finds them in the record; the near misses as the reactions and the flags count them.
fn check_summary(summary: &Summary, data: &RecordData, near: &[&FaultEvent]) {
    let (per, swarm) = brute_force(data);
    let sep = &summary.separation;
    assert_eq!(sep.d_min_m, D_MIN);
    for (i, u) in sep.uavs.iter().enumerate() {
        let (d, k, j) = per[i];
        assert_eq!(u.uav, i);
        let got = u.min_distance_m.unwrap();
        assert!((got - d).abs() < 1e-12, "UAV {i}: {u:?} vs {d}");
        assert!(
            (u.min_distance_t_s.unwrap() - data.states[i][k].t).abs() < 1e-9,
            "UAV {i}"
        );
        assert_eq!(u.min_distance_to, Some(j), "UAV {i}");
        let reactions = near
            .iter()
            .filter(|e| e.uav == UavRef::One(i as u32))
            .count();
        let s = &data.states[i];
        let edges = s
            .windows(2)
            .filter(|w| w[1].flags & NEAR_MISS != 0 && w[0].flags & NEAR_MISS == 0)
            .count()
            + usize::from(s[0].flags & NEAR_MISS != 0);
        assert_eq!(
            (u.near_misses as usize, reactions),
            (edges, edges),
            "UAV {i}"
        );
    }
    assert!((sep.min_distance_m.unwrap() - swarm.0).abs() < 1e-12);
    assert!((sep.min_distance_t_s.unwrap() - data.states[0][swarm.1].t).abs() < 1e-9);
    assert_eq!(sep.min_pair, Some(swarm.2));
    assert_eq!(sep.near_misses as usize, near.len());
    let counted = summary.reaction_counts.get("near_miss").copied();
    assert_eq!(counted, Some(near.len() as u64));
    let n = data.states.len();
    let below = (0..data.states[0].len())
        .filter(|&k| (0..n).any(|i| (i + 1..n).any(|j| distance(data, i, j, k) < D_MIN)))
        .count();
    assert_eq!(sep.below_d_min_ticks as usize, below);
}

#[test]
fn a_uav_thrown_at_another_by_a_gust_is_a_near_miss_and_the_summary_has_the_separation() {
    let (summary, data, faults) = fly("near-miss", &[]);
    assert_eq!(data.states.len(), 4);
    let ticks = data.states[0].len();
    assert!(data.states.iter().all(|s| s.len() == ticks));
    // The record's own positions: the pushed UAV really comes closer than d_min to another.
    let (_, swarm) = brute_force(&data);
    let at = data.states[0][swarm.1].t;
    eprintln!(
        "least distance {:.2e} m between UAVs {:?} at {at:.2} s",
        swarm.0, swarm.2
    );
    assert!(swarm.0 < D_MIN, "{swarm:?}");
    assert!(swarm.2.contains(&(PUSHED as usize)), "{swarm:?}");
    let near: Vec<&FaultEvent> = faults.iter().filter(|e| e.kind == "near_miss").collect();
    assert!(!near.is_empty(), "no near_miss among {faults:?}");
    eprintln!(
        "{} near_miss reactions, the first at {:.2} s",
        near.len(),
        near[0].t
    );
    check_events(&data, &near);
    check_summary(&summary, &data, &near);

    // d_min = 0 turns the check off: the same close passes, and no near miss.
    let (summary, data, faults) = fly("near-miss-off", &["controller.d_min=0"]);
    assert!(faults.iter().all(|e| e.kind != "near_miss"), "{faults:?}");
    assert!(data
        .states
        .iter()
        .flatten()
        .all(|s| s.flags & NEAR_MISS == 0));
    let sep = &summary.separation;
    assert_eq!(
        (sep.d_min_m, sep.near_misses, sep.below_d_min_ticks),
        (0.0, 0, 0)
    );
    assert!(sep.min_distance_m.is_some_and(|d| d < D_MIN), "{sep:?}");
}
