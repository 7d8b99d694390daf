//! The tables of a case, the summary over the cases, and the recommended wake-up strategy.

use serde::Serialize;

use super::{Args, CaseResult, Mode, Packet, Row, Schedule};


fn us(ns: u64) -> f64 {
    ns as f64 / 1e3
}

fn ratio(a: u64, b: u64) -> f64 {
    a as f64 / b.max(1) as f64
}

pub(super) fn print_case(r: &CaseResult, args: &Args, sched: Schedule) {
    println!();
    println!(
        "N = {} UAVs, P = {} reader processes ({} UAVs each), {} (host load average {:.1} at start):",
        r.n,
        r.readers,
        r.n.div_ceil(r.readers),
        if r.load {
            "under load (2 busy threads)"
        } else {
            "no added load"
        },
        r.load_average
    );
    println!(
        "{:<30} {:>19} {:>29} {:>15}",
        "", "plant CPU/tick µs", "wake-to-read latency µs", "reader CPU µs"
    );
    println!(
        "{:<30} {:>9} {:>9} {:>9} {:>9} {:>9} {:>15}",
        "transport, wake", "p50", "p99", "p50", "p99", "max", "per tick"
    );
    for row in r.rows.iter().flatten() {
        println!(
            "{:<30} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>15.1}",
            row.mode,
            us(row.publisher_cpu.p50_ns),
            us(row.publisher_cpu.p99_ns),
            us(row.latency.p50_ns),
            us(row.latency.p99_ns),
            us(row.latency.max_ns),
            row.reader_cpu_per_tick_ns / 1e3
        );
    }
    if let (Some(i), Some(u)) = (r.reference(), r.row(Mode::Uds)) {
        println!(
            "UDS / {}: plant CPU p50 {:.1}×, p99 {:.1}×; latency p50 {:.2}×, p99 {:.2}×",
            i.mode,
            ratio(u.publisher_cpu.p50_ns, i.publisher_cpu.p50_ns),
            ratio(u.publisher_cpu.p99_ns, i.publisher_cpu.p99_ns),
            ratio(u.latency.p50_ns, i.latency.p50_ns),
            ratio(u.latency.p99_ns, i.latency.p99_ns)
        );
    }
    print_notes(r, args, sched);
}

fn print_notes(r: &CaseResult, args: &Args, sched: Schedule) {
    print_publish_split(r);
    let faults: Vec<_> = r
        .rows
        .iter()
        .flatten()
        .filter(|row| row.minor_faults_per_tick >= 0.05)
        .map(|row| format!("{:.1} ({})", row.minor_faults_per_tick, row.mode))
        .collect();
    if !faults.is_empty() {
        println!("  plant minor page faults per tick: {}", faults.join(", "));
    }
    if sched.has(Mode::Sleep) {
        println!(
            "  sleep + poll (wake {} µs early, poll ≤ {} µs late): {} of {} ticks fell back to \
             blocking; {:.1} yields per tick",
            args.lead_us,
            args.poll_max_us,
            r.sleep_fallbacks,
            r.sleep_ticks,
            r.sleep_polls as f64 / r.sleep_ticks.max(1) as f64
        );
    }
    if sched.has(Mode::Wait) {
        println!(
            "  the WaitSet row's reader CPU includes one WaitSet set-up + tear-down per block of {} \
             ticks ({:.1} µs, {:.1} µs per tick); an agent builds it once",
            sched.block,
            us(r.waitset_setup_ns),
            us(r.waitset_setup_ns) / sched.block as f64
        );
    }
    println!(
        "  readers' getrusage: {:.1} µs per sample (all modes, start-up included); \
         skipped ticks {}, stale samples {}, UDS drops {}",
        r.rusage_per_tick_ns / 1e3,
        r.skipped,
        r.stale,
        r.uds_drops
    );
    if !r.gaps.is_empty() {
        let gaps: Vec<_> = r
            .gaps
            .iter()
            .map(|(i, t)| format!("reader {i} at tick {t} ({})", sched.mode(*t).label()))
            .collect();
        println!("  ticks first seen after a gap: {}", gaps.join("; "));
    }
}

/// Where an iceoryx2 publish spends its time, against a cache-hot memset of the sample.
fn print_publish_split(r: &CaseResult) {
    let (z, f, s) = (&r.loan, &r.fill, &r.send_and_notify);
    println!(
        "  iceoryx2 publish, wall p50 (p99) µs: loan of the {} entries {:.1} ({:.1}), \
         fill {:.1} ({:.1}), send + notify {:.1} ({:.1}); a cache-hot memset of a {} KB sample \
         of MAX_UAVS entries (what each publish zeroed before) takes {:.1}",
        r.n,
        us(z.p50_ns),
        us(z.p99_ns),
        us(f.p50_ns),
        us(f.p99_ns),
        us(s.p50_ns),
        us(s.p99_ns),
        std::mem::size_of::<Packet>() / 1000,
        us(r.zeroing_hot.p50_ns),
    );
}

/// Which wake-up strategy to make the default, and why.
#[derive(Debug, Serialize)]
pub(super) struct Advice {
    default: &'static str,
    reason: String,
}

/// The WaitSet's and sleep + poll's rows of every case that measured both.
type Pairs<'a> = Vec<(&'a CaseResult, &'a Row, &'a Row)>;

/// Sleep + poll wins only if its p99 holds against the WaitSet's in every case measured under
/// load, and if it costs the readers at most 1.5× the CPU (docs/ARCHITECTURE.md §9: spinning
/// starves solvers).
pub(super) fn recommend(results: &[CaseResult], sched: Schedule) -> Advice {
    if !(sched.has(Mode::Wait) && sched.has(Mode::Sleep)) {
        return Advice {
            default: Mode::Wait.label(),
            reason: "only one strategy was measured (use --wake both)".into(),
        };
    }
    let pairs: Pairs = results
        .iter()
        .filter_map(|r| Some((r, r.row(Mode::Wait)?, r.row(Mode::Sleep)?)))
        .collect();
    let against = against_sleep(results, &pairs);
    let (default, why) = if against.is_empty() {
        (
            Mode::Sleep,
            "sleep + poll keeps a p99 no worse than the WaitSet's, with and without load, at a CPU \
             cost within 1.5×"
                .to_string(),
        )
    } else {
        (
            Mode::Wait,
            format!(
                "the WaitSet stays: sleep + poll wins only if its tail holds and its CPU stays \
                 within 1.5×, and {}",
                against.join("; ")
            ),
        )
    };
    Advice {
        default: default.label(),
        reason: format!("{why} (WaitSet vs sleep + poll: {})", figures(&pairs)),
    }
}

/// The reasons against making sleep + poll the default (none: it wins).
fn against_sleep(results: &[CaseResult], pairs: &Pairs) -> Vec<&'static str> {
    let tail_holds = |loaded: bool| {
        pairs
            .iter()
            .filter(|(r, ..)| r.load == loaded)
            .all(|(_, w, s)| s.latency.p99_ns <= w.latency.p99_ns)
    };
    let cpu_ok = pairs
        .iter()
        .all(|(_, w, s)| s.reader_cpu_per_tick_ns <= 1.5 * w.reader_cpu_per_tick_ns);
    let mut against = Vec::new();
    if !results.iter().any(|r| r.load) {
        against.push("it was not measured under load (run with --load)");
    } else if !tail_holds(true) {
        against.push("its p99 under load is worse than the WaitSet's");
    }
    if !tail_holds(false) {
        against.push("its p99 without load is worse than the WaitSet's");
    }
    if !cpu_ok {
        against
            .push("it costs the readers more than 1.5× the WaitSet's CPU, which the solvers need");
    }
    against
}

/// The p99 and reader CPU of both strategies, per case.
fn figures(pairs: &Pairs) -> String {
    pairs
        .iter()
        .map(|(r, w, s)| {
            format!(
                "N={}{}: p99 {:.0} vs {:.0} µs, CPU {:.1} vs {:.1} µs/tick",
                r.n,
                if r.load { " loaded" } else { "" },
                us(w.latency.p99_ns),
                us(s.latency.p99_ns),
                w.reader_cpu_per_tick_ns / 1e3,
                s.reader_cpu_per_tick_ns / 1e3
            )
        })
        .collect::<Vec<_>>()
        .join("; ")
}

pub(super) fn print_summary(results: &[CaseResult], advice: &Advice) {
    println!();
    println!(
        "summary, UDS / iceoryx2 (WaitSet, or sleep + poll if only that ran), in the same runs:"
    );
    println!(
        "{:>6} {:>4} {:>8} {:>14} {:>14} {:>14} {:>14}",
        "N", "P", "load", "plant CPU p50", "plant CPU p99", "latency p50", "latency p99"
    );
    for r in results {
        let (Some(i), Some(u)) = (r.reference(), r.row(Mode::Uds)) else {
            continue;
        };
        println!(
            "{:>6} {:>4} {:>8} {:>13.1}× {:>13.1}× {:>13.2}× {:>13.2}×",
            r.n,
            r.readers,
            if r.load { "yes" } else { "no" },
            ratio(u.publisher_cpu.p50_ns, i.publisher_cpu.p50_ns),
            ratio(u.publisher_cpu.p99_ns, i.publisher_cpu.p99_ns),
            ratio(u.latency.p50_ns, i.latency.p50_ns),
            ratio(u.latency.p99_ns, i.latency.p99_ns)
        );
    }
    println!(
        "recommended default wake-up: {}: {}",
        advice.default, advice.reason
    );
}
