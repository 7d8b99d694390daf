//! `encircle report RUN.mcap`: the control metrics, the timing tables and the plots of a run, from
//! its record alone (see [`crate::report`]).

use std::path::PathBuf;
use std::process::ExitCode;

use crate::report;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The record of a run (`runs/<run-id>.mcap`).
    pub record: PathBuf,
    /// Where to draw the plots (default: next to the record, `<record>-plots/`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// What to print: the tables, the report as JSON, or the per-tick table as CSV.
    #[arg(long, value_parser = ["text", "json", "csv"], default_value = "text")]
    pub format: String,
    /// Skip the plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Also judge the `[[expect]]` rules of this TOML file (nothing else in it) against the
    /// record, besides the scenario's own.
    #[arg(long, value_name = "FILE.toml")]
    pub expect: Option<PathBuf>,
    /// Exit with status 4 when a rule is broken.
    #[arg(long)]
    pub check: bool,
}

pub fn main(args: Args) -> ExitCode {
    let mut data = match report::read(&args.record) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if let Some(path) = &args.expect {
        let rules = std::fs::read_to_string(path)
            .map_err(|e| format!("{}: {e}", path.display()))
            .and_then(|text| report::extra_rules(&data, &path.display().to_string(), &text));
        match rules {
            Ok(r) => data.extra_rules = r,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
        }
    }
    if let Some(why) = &data.truncated {
        eprintln!(
            "warning: {} is truncated ({why}); reporting up to t = {:.2} s",
            args.record.display(),
            data.sim_time_s()
        );
    }
    if args.format == "csv" {
        return then_check(&args, &data, emit(&report::csv(&data)));
    }
    let mut plots = Vec::new();
    if !args.no_plots && !data.ticks.is_empty() {
        match report::draw_plots(&data, &args.record, args.out.as_deref()) {
            Ok(p) => plots = p,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::FAILURE;
            }
        }
    }
    let shown = if args.format == "json" {
        emit(&report::json(&args.record, &data, &plots))
    } else {
        emit(&report::text(&args.record, &data, &plots))
    };
    then_check(&args, &data, shown)
}

/// After a report `shown` without error, `--check`'s status.
fn then_check(args: &Args, data: &report::RunData, shown: ExitCode) -> ExitCode {
    if args.check && shown == ExitCode::SUCCESS {
        checked(data)
    } else {
        shown
    }
}

/// Status 4 when a rule is broken, each violation on stderr.
fn checked(data: &report::RunData) -> ExitCode {
    let broken: Vec<String> = report::expectations(data)
        .into_iter()
        .flat_map(|r| r.violations)
        .collect();
    if broken.is_empty() {
        return ExitCode::SUCCESS;
    }
    eprintln!("encircle report: the run broke its expectations:");
    for v in &broken {
        eprintln!("  {v}");
    }
    ExitCode::from(encircle_monitor::EXIT_CONTRACT_BROKEN)
}

/// Writes `text` to standard output. A reader that stops early (`| head`) ends the output, not
/// the program with a panic; any other write error is reported.
fn emit(text: &str) -> ExitCode {
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: writing the report: {e}");
            ExitCode::FAILURE
        }
    }
}
