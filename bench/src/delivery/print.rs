//! The tables of a case (medians over the runs), the summary over the cases, and the advice.

use super::advice::{Advice, COMPARED};
use super::runs::{CaseMedian, Figures};
use super::{Args, Mode, Packet, Schedule};

fn us(ns: f64) -> f64 {
    ns / 1e3
}

pub(super) fn print_case(c: &CaseMedian, args: &Args, sched: Schedule) {
    println!();
    println!(
        "N = {} UAVs, P = {} reader processes ({} UAVs each), {}; medians of {} run(s) (host load \
         average at start {}):",
        c.n,
        c.readers,
        c.n.div_ceil(c.readers),
        if c.load {
            "under load (2 busy threads)"
        } else {
            "no added load"
        },
        c.runs,
        c.notes
            .load_averages
            .iter()
            .map(|l| format!("{l:.1}"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "{:<30} {:>19} {:>29} {:>9} {:>17}",
        "", "plant CPU/tick µs", "wake-to-read latency µs", "reader µs", "per reader, tick"
    );
    println!(
        "{:<30} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>5} {:>5} {:>5}",
        "transport, wake", "p50", "p99", "p50", "p99", "max", "CPU", "waits", "polls", "fallb"
    );
    for &m in sched.modes() {
        let Some(f) = c.mode(m) else { continue };
        println!(
            "{:<30} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>5.2} {:>5.1} {:>4.0}%",
            m.label(),
            us(f.plant_cpu_p50),
            us(f.plant_cpu_p99),
            us(f.latency_p50),
            us(f.latency_p99),
            us(f.latency_max),
            us(f.reader_cpu),
            f.waits_per_tick,
            f.polls_per_tick,
            f.fallback_share * 100.0
        );
    }
    print_notes(c, args, sched);
}

fn print_notes(c: &CaseMedian, args: &Args, sched: Schedule) {
    let n = &c.notes;
    print_split("iceoryx2 publish", &n.split_ipc, n.zeroing_hot_p50);
    if let Some(s) = &n.split_sem {
        print_split("iceoryx2-sem publish", s, n.zeroing_hot_p50);
    }
    if sched.has(Mode::Sleep) {
        println!(
            "  sleep + poll: wake {} µs early, poll ≤ {} µs late, then block",
            args.lead_us, args.poll_max_us
        );
    }
    if sched.modes().iter().any(|m| m.learns()) {
        println!(
            "  learned time: the readers' learned publish offset {:.1} µs (the agents' learner: p25 of \
             the last 32 iceoryx2 samples); wake {} µs before it, poll ≤ {} µs (pause: {}), then block",
            us(n.learned_offset_ns),
            args.margin_us,
            args.spin_us,
            args.pause.as_arg()
        );
    }
    if sched.has(Mode::Wait) {
        println!(
            "  the WaitSet row's reader CPU includes one WaitSet set-up + tear-down per block of {} \
             ticks ({:.1} µs, {:.1} µs per tick); an agent builds it once",
            sched.block,
            us(n.waitset_setup_ns),
            us(n.waitset_setup_ns) / sched.block as f64
        );
    }
    println!(
        "  readers' getrusage: {:.1} µs per sample (all modes, start-up included); over the runs: \
         skipped ticks {}, stale samples {}, UDS drops {}",
        us(n.rusage_per_tick_ns),
        n.skipped,
        n.stale,
        n.uds_drops
    );
    if !n.gaps.is_empty() {
        let gaps: Vec<_> = n
            .gaps
            .iter()
            .map(|(run, i, t)| {
                format!(
                    "run {} reader {i} at tick {t} ({})",
                    run + 1,
                    sched.mode(*t).label()
                )
            })
            .collect();
        println!("  ticks first seen after a gap: {}", gaps.join("; "));
    }
}

/// Where a publish spends its time, against a cache-hot memset of a sample of `MAX_UAVS`
/// entries (what every publish zeroed before the sample was sized to N).
fn print_split(what: &str, s: &[f64; 6], hot: f64) {
    println!(
        "  {what}, wall p50 (p99) µs: loan of the N entries {:.1} ({:.1}), fill {:.1} ({:.1}), \
         send + notify {:.1} ({:.1}); a cache-hot memset of a {} KB sample of MAX_UAVS entries \
         (what each publish zeroed before) takes {:.1}",
        us(s[0]),
        us(s[1]),
        us(s[2]),
        us(s[3]),
        us(s[4]),
        us(s[5]),
        std::mem::size_of::<Packet>() / 1000,
        us(hot),
    );
}

/// UDS / mode of a figure (above 1: the mode is better).
fn ratio(u: &Figures, f: &Figures, get: fn(&Figures) -> f64) -> f64 {
    get(u) / get(f).max(1.0)
}

pub(super) fn print_summary(cases: &[CaseMedian], sched: Schedule, advice: &Advice) {
    println!();
    println!(
        "summary, UDS / iceoryx2 mode from the medians (above 1×: the mode beats the socket), and \
         reader CPU per tick (the socket's in brackets):"
    );
    println!(
        "{:>6} {:>4} {:>5}  {:<28} {:>13} {:>13} {:>11} {:>11} {:>16}",
        "N",
        "P",
        "load",
        "mode",
        COMPARED[0].0,
        COMPARED[1].0,
        COMPARED[2].0,
        COMPARED[3].0,
        "reader CPU µs"
    );
    for c in cases {
        let Some(u) = c.mode(Mode::Uds) else { continue };
        for &m in sched.modes().iter().filter(|&&m| m != Mode::Uds) {
            let Some(f) = c.mode(m) else { continue };
            let r: Vec<f64> = COMPARED.iter().map(|(_, g)| ratio(u, f, *g)).collect();
            println!(
                "{:>6} {:>4} {:>5}  {:<28} {:>12.2}× {:>12.2}× {:>10.2}× {:>10.2}× {:>8.1} ({:.1})",
                c.n,
                c.readers,
                if c.load { "yes" } else { "no" },
                m.label(),
                r[0],
                r[1],
                r[2],
                r[3],
                us(f.reader_cpu),
                us(u.reader_cpu)
            );
        }
    }
    println!(
        "recommended default wake-up: {}{}: {}",
        advice.default,
        if advice.wins_everywhere {
            " (beats UDS everywhere)"
        } else {
            " (best by the rule; beats UDS not everywhere)"
        },
        advice.reason
    );
}
