//! `encircle scenarios`: the built-in scenario and the shipped `scenarios/*.toml`, one line each;
//! a campaign file (`campaign-*.toml`, docs/ARCHITECTURE.md §6.2) is listed as one, with its base.

use std::path::PathBuf;
use std::process::ExitCode;

use encircle_runtime::scenario::{ScenarioSource, PAPER_LMPC_TOML};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The folder of shipped scenarios (default: ./scenarios, else the one of the source tree).
    #[arg(long)]
    pub dir: Option<PathBuf>,
}

/// The first comment line of a scenario file: its description.
fn description(text: &str) -> String {
    text.lines()
        .find_map(|l| l.strip_prefix('#'))
        .map(|l| l.trim().to_string())
        .unwrap_or_default()
}

pub fn main(args: Args) -> ExitCode {
    println!(
        "{:<28} {:<8} {:>4} {:>7}  description",
        "scenario", "vehicle", "N", "secs"
    );
    let line = |name: &str, text: &str| match ScenarioSource::from_str(name, text)
        .and_then(|s| s.load())
    {
        Ok(s) => println!(
            "{:<28} {:<8} {:>4} {:>7}  {}",
            name,
            format!("{:?}", s.plant.vehicle).to_lowercase(),
            s.swarm.n,
            s.timing.duration,
            description(text)
        ),
        Err(e) => println!("{name:<28} INVALID: {e}"),
    };
    line("(built-in) paper-lmpc", PAPER_LMPC_TOML);
    if let Some(dir) = args
        .dir
        .clone()
        .filter(|d| d.is_dir())
        .or_else(encircle_tools::shipped_dir)
    {
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map(|d| {
                d.flatten()
                    .map(|e| e.path())
                    .filter(|p| p.extension().is_some_and(|x| x == "toml"))
                    .collect()
            })
            .unwrap_or_default();
        files.sort();
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap_or_default();
            let is_campaign = f
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with("campaign-"));
            if is_campaign {
                campaign_line(&f, &text);
            } else {
                line(&f.display().to_string(), &text);
            }
        }
    }
    ExitCode::SUCCESS
}

/// A campaign's line: its base's vehicle, N and duration, and its seeds.
fn campaign_line(path: &std::path::Path, text: &str) {
    let name = path.display().to_string();
    match crate::campaign::Campaign::parse(path, text) {
        Ok(c) => println!(
            "{:<28} {:<8} {:>4} {:>7}  campaign: {} seeds of {} — {}",
            name,
            format!("{:?}", c.base.plant.vehicle).to_lowercase(),
            c.base.swarm.n,
            c.base.timing.duration,
            c.seeds,
            c.base.name,
            description(text)
        ),
        Err(e) => println!("{name:<28} INVALID: {e}"),
    }
}
