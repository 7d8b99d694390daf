//! What the monitor shows while the run goes on: the timing table on stdout, the run's progress
//! on stderr. Neither is ever inside a plant or agent deadline.

use std::io::{IsTerminal, Write};

use encircle_record::table::table;
use encircle_runtime::clock::monotonic_ns;

use crate::book::Book;

/// How the monitor shows the contract while the run goes on.
#[derive(Debug, Clone, Copy)]
pub(crate) enum View {
    None,
    Plain,
    /// A table redrawn in place; `lines` is the height of the last one.
    Live {
        lines: usize,
    },
}

/// Shows the book's timing table at wall time `now`, with the misses since the last call.
pub(crate) fn show(view: &mut View, book: &mut Book, tick_s: f64, now: u64) {
    if matches!(view, View::None) {
        return;
    }
    let new = book.take_new_misses();
    let rows = table(&book.timing(), &new);
    let mut out = std::io::stdout().lock();
    let silent = book.silent_for(now, 500_000_000);
    match view {
        View::Plain => {
            let _ = writeln!(
                out,
                "t = {:.1} s{}",
                book.tick() as f64 * tick_s,
                if silent {
                    " (no state: is the plant stalled?)"
                } else {
                    ""
                }
            );
            for (line, _) in &rows {
                let _ = writeln!(out, "{line}");
            }
        }
        View::Live { lines } => {
            if *lines > 0 {
                let _ = write!(out, "\x1b[{}A", lines);
            }
            let _ = writeln!(
                out,
                "\x1b[2Kencircle monitor: t = {:.1} s{}",
                book.tick() as f64 * tick_s,
                if silent {
                    "  \x1b[31mno state: plant stalled?\x1b[0m"
                } else {
                    ""
                }
            );
            for (line, missed) in &rows {
                if *missed {
                    let _ = writeln!(out, "\x1b[2K\x1b[1;31m{line}\x1b[0m");
                } else {
                    let _ = writeln!(out, "\x1b[2K{line}");
                }
            }
            *lines = rows.len() + 1;
        }
        View::None => {}
    }
    let _ = out.flush();
}

/// The run's progress on stderr: simulated time, real-time factor, worst errors, misses.
pub(crate) struct Progress {
    bar: Option<indicatif::ProgressBar>,
    tick_s: f64,
    total: u64,
    started: u64,
    last: u64,
}

impl Progress {
    pub(crate) fn new(total_ticks: u64, tick_s: f64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = indicatif::ProgressBar::new(total_ticks);
            bar.set_style(
                indicatif::ProgressStyle::with_template("{bar:30} {percent:>3}% {msg}")
                    .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            bar
        });
        Self {
            bar,
            tick_s,
            total: total_ticks,
            started: monotonic_ns(),
            last: 0,
        }
    }

    pub(crate) fn update(&mut self, now: u64, tick: u64, worst: [f64; 3], misses: u64) {
        let every = if self.bar.is_some() {
            100_000_000
        } else {
            5_000_000_000
        };
        if now - self.last < every {
            return;
        }
        self.last = now;
        let sim = tick as f64 * self.tick_s;
        let wall = (now - self.started) as f64 * 1e-9;
        let msg = format!(
            "t {sim:.1}/{:.0} s  ×{:.1} real time  worst |r−R_D| {:.3} m  |φ̇−φ_D| {:.4} rad/s  |gap−2π/N| {:.3} rad  misses {misses}",
            self.total as f64 * self.tick_s,
            sim / wall.max(1e-9),
            worst[0],
            worst[1],
            worst[2]
        );
        match &self.bar {
            Some(bar) => {
                bar.set_position(tick);
                bar.set_message(msg);
            }
            None => eprintln!("progress: {msg}"),
        }
    }

    pub(crate) fn finish(self) {
        if let Some(bar) = self.bar {
            bar.finish_and_clear();
        }
    }
}
