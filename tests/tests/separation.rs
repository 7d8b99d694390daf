//! Separation (docs/ARCHITECTURE.md §4.4.1): no two UAVs closer than `controller.d_min`, read back
//! from the record of lockstep runs through real processes.

use std::sync::Mutex;
use std::time::Duration;

use encircle_tests::{
    convergence, json_summary, read_record, run_encircle, start_run, text, unique_run_id,
    workspace, RecordData, Scratch, TestRun,
};

/// The default d_min of the Qball-X4, m.
const D_MIN: f64 = 0.8;

/// The scale runs are heavy: one at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Per tick, the smallest distance between two UAVs and the pair, by a sweep along x: sorted by
/// x, only the points within `reach` in x of each other are compared (O(N) pairs per tick when
/// the UAVs are spread out, as they are kept).
fn closest_per_tick(data: &RecordData, reach: f64) -> Vec<(f64, usize, usize)> {
    let ticks = data.states.iter().map(Vec::len).min().unwrap_or(0);
    let mut pts: Vec<(f64, f64, usize)> = Vec::with_capacity(data.states.len());
    (0..ticks)
        .map(|k| {
            pts.clear();
            pts.extend(
                data.states
                    .iter()
                    .enumerate()
                    .map(|(i, s)| (s[k].x, s[k].y, i)),
            );
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut best = (f64::INFINITY, 0, 0);
            for a in 0..pts.len() {
                for b in pts[a + 1..].iter().take_while(|b| b.0 - pts[a].0 < reach) {
                    let d = (b.0 - pts[a].0).hypot(b.1 - pts[a].1);
                    if d < best.0 {
                        best = (d, pts[a].2, b.2);
                    }
                }
            }
            best
        })
        .collect()
}

/// The ticks at which some pair was closer than `d`, with the pair and distance (the first few).
fn below(closest: &[(f64, usize, usize)], d: f64) -> Vec<(usize, f64, usize, usize)> {
    closest
        .iter()
        .enumerate()
        .filter(|(_, c)| c.0 < d)
        .map(|(k, c)| (k, c.0, c.1, c.2))
        .collect()
}

fn lockstep_scale(tag: &str, file: &str, seconds: &str, uavs: usize) {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let scenario = workspace().join("scenarios").join(file);
    let TestRun {
        scratch: _s,
        record,
        run,
        ..
    } = start_run(
        tag,
        "lockstep",
        seconds,
        &[scenario.to_str().unwrap(), "--quiet"],
    );
    let out = run.finish(Duration::from_secs(300));
    assert!(out.status.success(), "{}", text(&out));
    let data = read_record(&record);
    assert_eq!(data.states.len(), uavs);
    let closest = closest_per_tick(&data, D_MIN);
    let bad = below(&closest, D_MIN);
    let min = closest.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
    eprintln!(
        "{file}: {} ticks, smallest separation {min:.3} m, {} ticks below d_min",
        closest.len(),
        bad.len()
    );
    assert!(
        bad.is_empty(),
        "{} ticks with a pair closer than d_min = {D_MIN} m, first (tick, m, UAV, UAV): {:?}",
        bad.len(),
        &bad[..bad.len().min(5)]
    );
}

#[test]
fn a_hundred_scattered_uavs_never_come_closer_than_d_min() {
    lockstep_scale("sep100", "scale-100.toml", "30", 100);
}

#[test]
fn a_thousand_scattered_uavs_never_come_closer_than_d_min() {
    lockstep_scale("sep1000", "scale-1000.toml", "2", 1000);
}

/// Runs the collision course with `extra` settings; returns the record and the summary's
/// formation settle time.
fn collision_course(tag: &str, extra: &[&str]) -> (RecordData, Option<f64>) {
    let scenario = workspace().join("scenarios/collision-course.toml");
    let mut args = vec![scenario.to_str().unwrap(), "--quiet"];
    args.extend_from_slice(extra);
    let TestRun {
        scratch: _s,
        record,
        run,
        ..
    } = start_run(tag, "lockstep", "120", &args);
    let out = run.finish(Duration::from_secs(300));
    assert!(out.status.success(), "{}", text(&out));
    let data = read_record(&record);
    let settle = data.summary.as_ref().and_then(|s| s.gaps_settle_s);
    (data, settle)
}

#[test]
fn the_collision_course_meets_without_separation_and_keeps_d_min_with_it() {
    let (free, _) = collision_course("cc0", &["--set", "controller.d_min=0"]);
    let min_free = closest_per_tick(&free, 10.0)
        .iter()
        .map(|c| c.0)
        .fold(f64::INFINITY, f64::min);
    let (kept, settle) = collision_course("cc1", &[]);
    let min_kept = closest_per_tick(&kept, 10.0)
        .iter()
        .map(|c| c.0)
        .fold(f64::INFINITY, f64::min);
    eprintln!(
        "collision course: closest {min_free:.3} m without separation, {min_kept:.3} m with it; \
         formation settles at {settle:?} s"
    );
    assert!(min_free < D_MIN, "the course must be a collision course");
    assert!(min_kept >= D_MIN, "{min_kept} m");
    let c = convergence(&kept, 1.5, 0.15);
    let settle = c.settle_gaps.expect("the gaps settle");
    eprintln!("collision course with separation: gaps settle at {settle:.2} s; {c:?}");
    assert!(c.final_r_err.iter().all(|e| *e < 1e-2), "{c:?}");
    assert!(c.final_gap_err < 1e-2, "{c:?}");
}

/// The collision course flown by the NMPC on unicycles: UAVs 0 and 1 on the same ray at 2.5 m
/// and 1.0 m, every vehicle heading −π/2 at the start.
const UNICYCLE_COURSE: [&str; 8] = [
    "--set",
    "controller.kind=nmpc",
    "--set",
    "plant.vehicle=unicycle",
    "--set",
    "plant.initial=[[0.0, 2.5], [0.0, 1.0], [0.0, -1.5]]",
    "--set",
    "plant.unicycle.initial_heading=-1.5708",
];

#[test]
fn the_nmpc_keeps_d_min_on_a_unicycle_collision_course() {
    let closest = |tag: &str, extra: &[&str]| {
        let mut args = UNICYCLE_COURSE.to_vec();
        args.extend_from_slice(extra);
        let (data, settle) = collision_course(tag, &args);
        let min = closest_per_tick(&data, 10.0)
            .iter()
            .map(|c| c.0)
            .fold(f64::INFINITY, f64::min);
        (min, settle, data)
    };
    let (free, _, _) = closest("ccn0", &["--set", "controller.d_min=0"]);
    let (kept, settle, data) = closest("ccn1", &[]);
    eprintln!("unicycle course: closest {free:.3} m without separation, {kept:.3} m with it");
    assert!(
        free < D_MIN,
        "the course must be a collision course: {free} m"
    );
    assert!(kept >= D_MIN, "{kept} m");
    assert!(settle.is_some(), "the formation must still settle");
    let c = convergence(&data, 1.5, 0.15);
    assert!(c.final_gap_err < 5e-2, "{c:?}");
}

#[test]
fn separation_leaves_the_paper_case_alone() {
    let settle = |extra: &[&str]| {
        let scratch = Scratch::new("sep-paper");
        let record = scratch.path("p.mcap");
        let mut args = vec!["run", "--mode", "lockstep", "--json", "--quiet", "--record"];
        args.push(record.to_str().unwrap());
        args.extend_from_slice(extra);
        let out = run_encircle(&unique_run_id("sep-paper"), &args, Duration::from_secs(300));
        assert!(out.status.success(), "{}", text(&out));
        json_summary(&out)
    };
    let (with, without) = (settle(&[]), settle(&["--set", "controller.d_min=0"]));
    for (a, b) in with.uavs.iter().zip(&without.uavs) {
        for (x, y) in [
            (a.settle_radius_s, b.settle_radius_s),
            (a.settle_phidot_s, b.settle_phidot_s),
        ] {
            let (x, y) = (x.expect("settles"), y.expect("settles"));
            assert!((x - y).abs() < 0.1, "{x} s with separation, {y} s without");
        }
    }
    let (x, y) = (with.gaps_settle_s.unwrap(), without.gaps_settle_s.unwrap());
    assert!(
        (x - y).abs() < 0.1,
        "gaps: {x} s with separation, {y} s without"
    );
}

/// Under `plant.failsafe = "hover"` a crashed agent's vehicle hovers where it was, on the
/// circle, out of the formation, for good: the others keep d_min from it (before, they flew
/// through it: 0.3 mm in this run) and still re-space to 2π/3, passing it outside.
#[test]
fn the_survivors_keep_d_min_from_a_crashed_uav_and_re_space_past_it() {
    let scratch = Scratch::new("sepcrash");
    let file = scratch.path("crash.toml");
    std::fs::write(
        &file,
        "name = \"crash-obstacle\"\n[swarm]\nn = 4\nr_d = 1.5\nphi_d = 0.15\ngamma = 0.2\n\
         gamma_recovery = 0.6\n[plant]\nvehicle = \"qball\"\nfailsafe = \"hover\"\n\
         initial = [[1.5, 0.0], [0.0, 1.5], [-1.5, 0.0], [0.0, -1.5]]\n\
         [timing]\nmode = \"lockstep\"\nduration = 30.0\nsetpoint_timeout = 0.2\n\
         removal_timeout = 1.0\nlockstep_timeout = 1.0\n[supervisor]\nrestart = false\n\
         [[fault]]\nat = 5.0\nuav = 1\nkind = \"agent_crash\"\n",
    )
    .unwrap();
    let record = scratch.path("run.mcap");
    let out = run_encircle(
        &unique_run_id("sepcrash"),
        &[
            "run",
            file.to_str().unwrap(),
            "--quiet",
            "--json",
            "--record",
            record.to_str().unwrap(),
        ],
        Duration::from_secs(300),
    );
    assert!(out.status.success(), "{}", text(&out));
    let s = json_summary(&out);
    let data = read_record(&record);
    let closest = closest_per_tick(&data, 10.0);
    let least = closest.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
    eprintln!(
        "crashed UAV as an obstacle: closest {least:.3} m; gaps settle at {:?} s",
        s.gaps_settle_s
    );
    assert!(least >= D_MIN, "{least} m: {:?}", below(&closest, D_MIN));
    assert_eq!(s.separation.near_misses, 0, "{:?}", s.separation);
    assert!(
        s.gaps_settle_s.is_some(),
        "the three re-space: {:?}",
        s.uavs
    );
}
