//! `encircle conform plant -- CMD ARGS…`: the bench's plant command flies a fixed set of lockstep
//! cases in place of ours, and each record is compared with our plant's, bit for bit.
//! `encircle conform agent --uav I -- CMD ARGS…`: the bench's controller flies UAV I, held to the
//! answer rules and the deadlines. See [`crate::conform`] and docs/PROTOCOL.md §6.
//!
//! Exit status: 0 when every case passes, 1 when one fails, 2 for bad input.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use encircle_runtime::paths::RunDir;
use encircle_runtime::service::Domain;

use crate::conform::{flag_names, select, Case, RunFacts, AGENT_CASES, PLANT_CASES};
use crate::replay::compare::{first_divergence, Channel, Tolerance, Trace, Value};

#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(clap::Subcommand, Debug)]
pub enum What {
    /// The bench's plant (`-- CMD ARGS…`) flies every case in place of `encircle plant`; each
    /// record must equal ours bit for bit.
    Plant {
        /// The bench flies unicycles: add the NMPC case.
        #[arg(long)]
        unicycle: bool,
        #[command(flatten)]
        common: Common,
    },
    /// The bench's controller (`-- CMD ARGS…`) flies UAV `--uav`, beside our agents; it must
    /// answer every sample once, release on the grid, and meet the deadlines.
    Agent {
        /// The UAV the bench's agent flies.
        #[arg(long)]
        uav: usize,
        #[command(flatten)]
        common: Common,
    },
}

#[derive(clap::Args, Debug)]
pub struct Common {
    /// Run only this case (repeatable); `--list` names them.
    #[arg(long = "case", value_name = "NAME")]
    pub cases: Vec<String>,
    /// List the cases and end.
    #[arg(long)]
    pub list: bool,
    /// Keep every case's scenario, records and logs here (default: a temporary directory,
    /// removed when every case passes).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// The longest a case may take, wall time, s.
    #[arg(long, default_value_t = 120.0)]
    pub timeout: f64,
    /// The bench's command and its arguments. `{run_id}`, `{scenario}`, `{run_dir}`,
    /// `{subscribers}` (and `{uav}`) are replaced; the same are in ENCIRCLE_RUN_ID,
    /// ENCIRCLE_SCENARIO, ENCIRCLE_RUN_DIR, ENCIRCLE_EXPECT_SUBSCRIBERS (ENCIRCLE_UAV).
    #[arg(last = true, required_unless_present = "list", value_name = "CMD")]
    pub command: Vec<String>,
}

/// Exit status of bad input.
const EXIT_BAD_INPUT: u8 = 2;
/// How long the start-up line may take to come.
const START_LIMIT: Duration = Duration::from_secs(30);
/// How long the bench's process may take to end after the run did.
const END_GRACE: Duration = Duration::from_secs(5);
/// The window of a case's misbehaving agent, s.
const MISBEHAVE_WINDOW: (f64, f64) = (0.5, 1.5);

pub fn main(args: Args) -> ExitCode {
    let (cases, common, uav, tag) = match &args.what {
        What::Plant { unicycle, common } => (
            select(PLANT_CASES, &common.cases, *unicycle),
            common,
            None,
            "plant",
        ),
        What::Agent { uav, common } => (
            select(AGENT_CASES, &common.cases, true),
            common,
            Some(*uav),
            "agent",
        ),
    };
    let cases = match cases {
        Ok(c) => c,
        Err(e) => return bad_input(&e),
    };
    if common.list {
        for c in &cases {
            println!("{:<16} {}", c.name, c.what);
        }
        return ExitCode::SUCCESS;
    }
    if !(common.timeout.is_finite() && common.timeout > 0.0) {
        return bad_input("--timeout: give a number of seconds > 0");
    }
    let dir = common.out.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("encircle-conform-{}", std::process::id()))
    });
    if let Err(e) = std::fs::create_dir_all(&dir) {
        return bad_input(&format!("{}: {e}", dir.display()));
    }
    let job = Job {
        bench: &common.command,
        dir: &dir,
        limit: Duration::from_secs_f64(common.timeout),
        uav,
    };
    let mut passed = 0;
    for case in &cases {
        let verdict = match uav {
            None => job.plant_case(case),
            Some(_) => job.agent_case(case),
        };
        match verdict {
            Ok(line) => {
                passed += 1;
                println!("conform {tag}: {}: pass ({line})", case.name);
            }
            Err(why) => println!("conform {tag}: {}: FAIL {why}", case.name),
        }
    }
    println!("conform {tag}: {passed} of {} cases pass", cases.len());
    if passed == cases.len() && common.out.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    } else {
        println!(
            "conform {tag}: scenarios, records and logs in {}",
            dir.display()
        );
    }
    if passed == cases.len() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

fn bad_input(e: &str) -> ExitCode {
    eprintln!("error: conform: {e}");
    ExitCode::from(EXIT_BAD_INPUT)
}

/// What every case of one `conform` shares.
struct Job<'a> {
    bench: &'a [String],
    dir: &'a Path,
    limit: Duration,
    /// The bench agent's UAV (`conform agent`).
    uav: Option<usize>,
}

/// One run of a case, as it ended.
struct Flight {
    status: Option<ExitStatus>,
    /// What the launcher said on stderr.
    said: String,
    record: PathBuf,
}

impl Flight {
    fn trace(&self) -> Result<Trace, String> {
        crate::replay::read(&self.record)
            .map(|r| r.trace)
            .map_err(|e| e.to_string())
    }

    /// Why the run did not end cleanly, with the launcher's last lines, if it did not.
    fn failure(&self, who: &str, log: &Path) -> Option<String> {
        let ok = self.status.is_some_and(|s| s.success());
        if ok {
            return None;
        }
        let tail: Vec<&str> = self.said.lines().rev().take(6).collect();
        let ended = match self.status {
            Some(s) => format!("ended with {s}"),
            None => "did not end in time (killed)".into(),
        };
        Some(format!(
            "{who}: the run {ended}; the launcher said:\n    {}\n  the bench's output: {}",
            tail.into_iter().rev().collect::<Vec<_>>().join("\n    "),
            log.display()
        ))
    }
}

impl Job<'_> {
    fn scenario_file(&self, case: &Case) -> Result<PathBuf, String> {
        let toml = case.scenario_toml().map_err(|e| e.to_string())?;
        let file = self.dir.join(format!("{}.toml", case.name));
        std::fs::write(&file, toml).map_err(|e| format!("{}: {e}", file.display()))?;
        Ok(file)
    }

    fn run_id(case: &Case, side: &str) -> String {
        format!("conform-{}-{}-{side}", std::process::id(), case.name)
    }

    /// A plant case: ours, then the bench's, and the first divergence of their records.
    fn plant_case(&self, case: &Case) -> Result<String, String> {
        let file = self.scenario_file(case)?;
        let ours = self.fly(case, &file, "ours", false)?;
        let log = self.dir.join(format!("{}-bench.log", case.name));
        if let Some(why) = ours.failure("our plant", &log) {
            return Err(why);
        }
        let theirs = self.fly(case, &file, "bench", true)?;
        if let Some(why) = theirs.failure("the bench's plant", &log) {
            return Err(why);
        }
        let (a, b) = (ours.trace()?, theirs.trace()?);
        match first_divergence(&a, &b, Tolerance::Exact) {
            None => Ok(format!(
                "{} ticks, {} setpoints, bit for bit",
                a.states.len(),
                a.setpoints.len()
            )),
            Some(d) => {
                let what = match (d.channel, d.seq) {
                    (Channel::Setpoint, Some(seq)) => format!("setpoint (seq {seq})"),
                    _ => d.channel.as_str().into(),
                };
                let bits = match (d.field, &d.recorded, &d.replayed) {
                    ("flags", Value::U64(a), Value::U64(b)) => {
                        let group = match d.channel {
                            Channel::State => "uav",
                            Channel::Setpoint => "setpoint",
                        };
                        format!(" ({} vs {})", flag_names(group, *a), flag_names(group, *b))
                    }
                    _ => String::new(),
                };
                Err(format!(
                    "at tick {} (t = {:?} s), UAV {}, {what}, field {}: ours {}, the bench's {}{bits}",
                    d.tick, d.t, d.uav, d.field, d.recorded, d.replayed
                ))
            }
        }
    }

    /// An agent case: the bench's agent flies UAV `uav` under `--check`; its setpoints must
    /// keep the answer rules.
    fn agent_case(&self, case: &Case) -> Result<String, String> {
        let file = self.scenario_file(case)?;
        let flight = self.fly(case, &file, "bench", true)?;
        let log = self.dir.join(format!("{}-bench.log", case.name));
        let scenario =
            encircle_tools::load_scenario(Some(&file), &[]).map_err(|e| e.to_string())?;
        let uav = self.uav.unwrap_or(0);
        // The answer rules first: a breach of them explains the misses that follow from it.
        let rules = flight
            .trace()
            .and_then(|t| crate::conform::answer_rules(&t, &scenario, uav));
        if let Err(why) = &rules {
            if flight.record.exists() {
                return Err(why.clone());
            }
        }
        if let Some(why) = flight.failure("the bench's agent", &log) {
            return Err(why);
        }
        rules
    }

    /// Flies `case` (scenario `file`) under the launcher, on run id `<case>-<side>`, with the
    /// bench's command in place of our plant (or of UAV `uav`'s agent) if `bench`.
    fn fly(&self, case: &Case, file: &Path, side: &str, bench: bool) -> Result<Flight, String> {
        let id = Self::run_id(case, side);
        let record = self.dir.join(format!("{}-{side}.mcap", case.name));
        let exe = std::env::current_exe().map_err(|e| format!("this program's path: {e}"))?;
        let mut launcher = Command::new(&exe);
        launcher.arg("run").arg(file);
        launcher
            .args(["--quiet", "--run-id", &id, "--record"])
            .arg(&record);
        let plant_bench = bench && self.uav.is_none();
        if plant_bench {
            launcher.arg("--external-plant");
        }
        let agent = self.uav.filter(|_| bench).or(case.hostile.map(|h| h.uav));
        if let Some(i) = agent {
            launcher.args(["--external-agent", &i.to_string()]);
        }
        if self.uav.is_some() {
            launcher.arg("--check");
        }
        let (mut child, said) = spawn_watched(&mut launcher)?;
        let mut others = Others::default();
        let up = wait_for(&said, &mut child, "processes started", START_LIMIT);
        let started = if up {
            self.start_others(case, file, &id, side, bench, &mut others)
        } else {
            Ok(())
        };
        if let Err(e) = started {
            let _ = child.kill();
            let _ = child.wait();
            others.end(Duration::ZERO);
            Domain::remove_files(&id);
            return Err(e);
        }
        let status = wait_or_kill(&mut child, self.limit);
        others.end(END_GRACE);
        Domain::remove_files(&id);
        let said = said.lock().map(|s| s.clone()).unwrap_or_default();
        Ok(Flight {
            status,
            said,
            record,
        })
    }

    /// Starts a case's misbehaving agent, and the bench's command if `bench`, on run `id`.
    fn start_others(
        &self,
        case: &Case,
        file: &Path,
        id: &str,
        side: &str,
        bench: bool,
        others: &mut Others,
    ) -> Result<(), String> {
        let exe = std::env::current_exe().map_err(|e| format!("this program's path: {e}"))?;
        {
            if let Some(h) = case.hostile {
                let log = self.dir.join(format!("{}-{side}-agent.log", case.name));
                let mut cmd = Command::new(&exe);
                cmd.args(["agent", "--uav", &h.uav.to_string(), "--domain", id]);
                cmd.arg("--scenario").arg(file);
                let (from, until) = MISBEHAVE_WINDOW;
                cmd.args(["--misbehave", h.misbehave]);
                cmd.args(["--misbehave-from", &from.to_string()]);
                cmd.args(["--misbehave-until", &until.to_string()]);
                others.spawn(cmd, &log)?;
            }
            if bench {
                let facts = facts(id, self.uav);
                let log = self.dir.join(format!("{}-bench.log", case.name));
                let argv = facts.substitute(self.bench);
                let mut cmd = Command::new(&argv[0]);
                cmd.args(&argv[1..]);
                for (_, var, value) in facts.pairs() {
                    cmd.env(var, value);
                }
                others.spawn(cmd, &log)?;
            }
        }
        Ok(())
    }
}

/// What the bench is told of run `id`: the run directory's scenario and subscriber count.
fn facts(id: &str, uav: Option<usize>) -> RunFacts {
    let dir = RunDir::new(id);
    let subscribers = std::fs::read_to_string(dir.expected_subscribers())
        .ok()
        .and_then(|t| t.trim().parse().ok())
        .unwrap_or(0);
    RunFacts {
        run_id: id.into(),
        scenario: dir.scenario().display().to_string(),
        run_dir: dir.root().display().to_string(),
        subscribers,
        uav,
    }
}

/// Starts `cmd` with its stderr collected, line by line, into the returned buffer.
fn spawn_watched(cmd: &mut Command) -> Result<(Child, Arc<Mutex<String>>), String> {
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .env("RUST_LOG", "warn")
        .spawn()
        .map_err(|e| format!("cannot start the launcher: {e}"))?;
    let pipe = child.stderr.take().expect("piped stderr");
    let said = Arc::new(Mutex::new(String::new()));
    let sink = Arc::clone(&said);
    std::thread::spawn(move || {
        for line in BufReader::new(pipe).lines().map_while(Result::ok) {
            if let Ok(mut s) = sink.lock() {
                s.push_str(&line);
                s.push('\n');
            }
        }
    });
    Ok((child, said))
}

/// Waits until `said` holds `line` (true), or the child ended or `limit` passed (false).
fn wait_for(said: &Arc<Mutex<String>>, child: &mut Child, line: &str, limit: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if said.lock().is_ok_and(|s| s.contains(line)) {
            return true;
        }
        if matches!(child.try_wait(), Ok(Some(_))) {
            return false;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    false
}

/// The child's exit status, or `None` after killing it at `limit`.
fn wait_or_kill(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let start = Instant::now();
    loop {
        if let Ok(Some(s)) = child.try_wait() {
            return Some(s);
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The processes a case starts beside the launcher: the bench's, a misbehaving agent.
#[derive(Default)]
struct Others(Vec<Child>);

impl Others {
    /// Starts `cmd` with its output into `log`.
    fn spawn(&mut self, mut cmd: Command, log: &Path) -> Result<(), String> {
        let file = std::fs::File::create(log).map_err(|e| format!("{}: {e}", log.display()))?;
        let err = file
            .try_clone()
            .map_err(|e| format!("{}: {e}", log.display()))?;
        let child = cmd
            .stdin(Stdio::null())
            .stdout(file)
            .stderr(err)
            .spawn()
            .map_err(|e| format!("cannot start {:?}: {e}", cmd.get_program()))?;
        self.0.push(child);
        Ok(())
    }

    /// Waits up to `grace` for them to end, then kills those still running.
    fn end(&mut self, grace: Duration) {
        let start = Instant::now();
        for c in &mut self.0 {
            while matches!(c.try_wait(), Ok(None)) && start.elapsed() < grace {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
