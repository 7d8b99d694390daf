//! `encircle fmu info|simulate`: what the importer reads in an FMU, and one instance stepped on
//! its own (the check against a third-party FMI tool drives it).

use std::path::PathBuf;
use std::process::ExitCode;

use encircle_fmu::{Fmu, Simulation};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(clap::Subcommand, Debug)]
pub enum Command {
    /// FMI version, model identifier, interfaces, platforms in the archive, and every variable
    /// (name, value reference, causality, variability, type, start).
    Info {
        /// The `.fmu` file.
        path: PathBuf,
    },
    /// One co-simulation instance: parameters and inputs set, initialised at t = 0, a row at
    /// t = 0 and after every doStep of --step until --stop, every output in
    /// modelDescription.xml order (values as shortest round-trip decimals).
    Simulate(SimulateArgs),
}

#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    /// The `.fmu` file.
    pub path: PathBuf,
    /// Communication step, s.
    #[arg(long)]
    pub step: f64,
    /// End time, s.
    #[arg(long)]
    pub stop: f64,
    /// A parameter, set before initialisation; repeatable.
    #[arg(long = "param", value_name = "NAME=VALUE", value_parser = name_value)]
    pub params: Vec<(String, f64)>,
    /// An input, set before initialisation and held; repeatable.
    #[arg(long = "input", value_name = "NAME=VALUE", value_parser = name_value)]
    pub inputs: Vec<(String, f64)>,
    /// The CSV to write (`-`: standard output).
    #[arg(long)]
    pub out: PathBuf,
}

fn name_value(s: &str) -> Result<(String, f64), String> {
    let (name, value) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?}: expected NAME=VALUE"))?;
    let v: f64 = value
        .trim()
        .parse()
        .map_err(|e| format!("{s:?}: the value is not a number ({e})"))?;
    Ok((name.trim().to_string(), v))
}

pub fn main(args: Args) -> ExitCode {
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn run(args: Args) -> Result<(), String> {
    match args.command {
        Command::Info { path } => {
            let fmu = Fmu::read(&path).map_err(|e| e.to_string())?;
            print!("{}", encircle_fmu::info(&fmu));
            Ok(())
        }
        Command::Simulate(a) => {
            let fmu = Fmu::open(&a.path).map_err(|e| e.to_string())?;
            let sim = Simulation {
                step: a.step,
                stop: a.stop,
                parameters: a.params,
                inputs: a.inputs,
            };
            let mut csv = Vec::new();
            encircle_fmu::simulate(&fmu, &sim, &mut csv).map_err(|e| e.to_string())?;
            if a.out.as_os_str() == "-" {
                use std::io::Write;
                std::io::stdout()
                    .write_all(&csv)
                    .map_err(|e| e.to_string())
            } else {
                std::fs::write(&a.out, csv).map_err(|e| format!("{}: {e}", a.out.display()))
            }
        }
    }
}
