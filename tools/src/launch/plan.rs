//! The plan of a run: from the scenario and the launcher's options to the children to start, each
//! with its command line and what the supervisor expects of it. Pure: it starts nothing, and every
//! decision about which processes a side runs is made here.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::time::Duration;

use encircle_runtime::scenario::{FaultKind, Mode, Scenario, UavSelect};

/// Which launcher this is. A run over hosts (`[deploy]`) has one per host: the plant's host
/// (the near side) and every other host (a far side).
#[derive(Debug, Clone, PartialEq)]
pub enum Side {
    /// The whole run on one host: recorder, agents, plant.
    Single,
    /// The plant's host of a run over hosts: recorder, plant, its agents and a tunnel; it starts
    /// the plant once every other host says it is ready.
    Near(Link),
    /// Another host (`encircle run --host NAME`): its agents and a tunnel.
    Far(Link),
}

/// What a host of a run over a link needs to know of it.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    /// How long a host waits for the others (`deploy.connect_timeout`).
    pub connect_timeout: Duration,
    /// Where the plant host's tunnel listens.
    pub listen: String,
    /// Where this host's tunnel connects (the plant host's: where it listens).
    pub connect: String,
    /// This host: its index in `deploy.host`, and its name.
    pub host: usize,
    pub name: String,
    /// The plant's host: the other hosts, each of which must say it is ready before the plant
    /// starts. Another host: empty.
    pub hosts: Vec<FarHost>,
    /// The plant's host: it starts the other hosts itself (`deploy.start_far`, and no `--host`).
    pub start_hosts: bool,
    /// How many agent processes this host runs.
    pub agents: usize,
    /// This host's first UAV, which names it in its `lifecycle` events (`NO_UAV` for the
    /// plant's).
    pub uav: u32,
}

/// A host other than the plant's, as the plant's launcher knows it.
#[derive(Debug, Clone, PartialEq)]
pub struct FarHost {
    pub index: usize,
    pub name: String,
    /// Its first UAV, which names it in its `lifecycle` events.
    pub uav: u32,
}

impl Side {
    /// The side a launcher is, from the scenario and `--host` (the plant's host when none; an
    /// unknown name is an error that lists the hosts). `--host` of the plant's host runs it
    /// alone: the other hosts are started elsewhere.
    pub fn of(scenario: &Scenario, host: Option<&str>) -> Result<Self, String> {
        let d = &scenario.deploy;
        if !d.is_split() {
            return match host {
                None => Ok(Self::Single),
                Some(h) => Err(format!(
                    "--host {h}: the scenario runs on one host ([deploy] lists no hosts)"
                )),
            };
        }
        let index = match host {
            None => d.plant_index(),
            Some(h) => d.find(h).map(|(i, _)| i).ok_or_else(|| {
                let names: Vec<&str> = d.host.iter().map(|h| h.name.as_str()).collect();
                format!("--host {h}: the deployment has no such host; its hosts are {names:?}")
            })?,
        };
        let n = scenario.swarm.n;
        let hosts = (d.far_hosts())
            .map(|(i, h)| FarHost {
                index: i,
                name: h.name.clone(),
                uav: d.uavs_of(i, n).first().copied().unwrap_or(0) as u32,
            })
            .collect();
        let near = index == d.plant_index();
        let link = Link {
            connect_timeout: Duration::from_secs_f64(d.connect_timeout),
            listen: d.listen_endpoint().to_string(),
            connect: d.connect_endpoint(index).to_string(),
            host: index,
            name: d.host[index].name.clone(),
            hosts: if near { hosts } else { Vec::new() },
            start_hosts: near && d.start_far && host.is_none(),
            agents: agent_processes(scenario, index).len(),
            uav: match near {
                true => encircle_runtime::msg::NO_UAV,
                false => d.uavs_of(index, n).first().map_or(0, |&u| u as u32),
            },
        };
        Ok(if near {
            Self::Near(link)
        } else {
            Self::Far(link)
        })
    }

    pub fn is_far(&self) -> bool {
        matches!(self, Self::Far(_))
    }

    pub fn link(&self) -> Option<&Link> {
        match self {
            Self::Single => None,
            Self::Near(l) | Self::Far(l) => Some(l),
        }
    }

    /// The index in `deploy.host` of this launcher's host (the plant's, 0, without hosts).
    pub fn host(&self, scenario: &Scenario) -> usize {
        self.link()
            .map_or_else(|| scenario.deploy.plant_index(), |l| l.host)
    }
}

/// What a child process is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Monitor,
    Agent(usize),
    /// An agent host: UAVs `a..b` in one process (`[swarm] agents_per_process` > 1).
    Host(usize, usize),
    Plant,
    /// This side's end of the link (`encircle-tunnel`).
    Tunnel,
    /// The launcher of another host (`encircle run --host NAME`, its index in `deploy.host`),
    /// started by the plant host's.
    FarHost(usize),
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Monitor => write!(f, "monitor"),
            Self::Agent(i) => write!(f, "agent {i}"),
            Self::Host(a, b) => write!(f, "agents {a}..{b}"),
            Self::Plant => write!(f, "plant"),
            Self::Tunnel => write!(f, "tunnel"),
            Self::FarHost(i) => write!(f, "host {i}"),
        }
    }
}

/// The executable a child runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Program {
    /// This `encircle` binary.
    Encircle,
    /// `encircle-tunnel`, next to it.
    Tunnel,
    /// This binary, in network namespace `netns` (`ip netns exec`).
    EncircleIn(String),
}

/// When a child starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    AtOnce,
    /// The plant host's plant: once every other host is up across the link.
    WhenFarSideReady,
}

/// What the end of a child means for the run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndsRun {
    /// Nothing: the run goes on without it.
    Never,
    /// Its death, unless it is restarted (a tunnel).
    WhenDown,
    /// Any end: a plant that finishes has completed the run, and one that dies and is not
    /// restarted leaves the swarm nothing to fly.
    WhenEnded,
}

/// Whether a child that died may be started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Restart {
    /// With `[supervisor] restart = true`, up to `max_restarts` times, with the same arguments.
    OnCrash,
    /// As `OnCrash`, with `--resume` (a plant continues the run's clock).
    Resuming,
    /// Never, and why.
    Never(NoRestart),
}

/// Why a child is never restarted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoRestart {
    /// A second recorder would overwrite the record.
    Recorder,
    /// A lockstep plant cannot resume: its clock is the run.
    LockstepPlant,
}

/// One child of the plan.
#[derive(Debug, Clone, PartialEq)]
pub struct ChildPlan {
    pub role: Role,
    pub program: Program,
    /// The subcommand and its own arguments.
    pub args: Vec<String>,
    /// The arguments that join it to the run (domain, scenario, side), after `args`.
    pub join: Vec<String>,
    pub start: Start,
    pub ends_run: EndsRun,
    pub restart: Restart,
    /// The UAVs it controls (empty for every process but agents and hosts).
    pub uavs: Range<usize>,
    /// SIGKILLs of it that the fault timeline plans.
    pub planned_kills: u32,
}

impl ChildPlan {
    /// Its command line; `resumed` for a restart (a plant then gets `--resume`).
    pub fn argv(&self, resumed: bool) -> Vec<String> {
        let mut argv = self.args.clone();
        if resumed && self.restart == Restart::Resuming {
            argv.push("--resume".into());
        }
        argv.extend(self.join.iter().cloned());
        argv
    }

    /// Whether an injected crash of `target` hits this child.
    pub fn hit_by(&self, target: KillTarget) -> bool {
        match target {
            KillTarget::Uav(i) => self.uavs.contains(&i) && !matches!(self.role, Role::FarHost(_)),
            KillTarget::Plant => self.role == Role::Plant,
            KillTarget::Host(i) => self.role == Role::FarHost(i),
        }
    }
}

/// What an injected crash (`encircle inject agent_crash | plant_crash | host_crash`) kills.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KillTarget {
    /// The process that controls this UAV (its agent, or its agent host).
    Uav(usize),
    Plant,
    /// The launcher of this host (an index in `deploy.host`), and every process it started.
    Host(usize),
}

/// The launcher's options that shape the plan.
#[derive(Debug, Clone)]
pub struct Options {
    pub run_id: String,
    /// The MCAP record (the recorder's output; the plant's report and the far side's record
    /// are named after it).
    pub record: PathBuf,
    /// The fully resolved scenario the children read.
    pub resolved: PathBuf,
    /// The flags forwarded to the recorder: the timing contract's (none without `--check`) and
    /// the live view's (`--foxglove`).
    pub contract: Vec<String>,
    /// No progress display.
    pub quiet: bool,
    /// Start no recorder.
    pub no_monitor: bool,
}

/// Where the plant's own report goes, next to the record.
pub fn plant_report_path(record: &Path) -> PathBuf {
    record.with_extension("plant.json")
}

/// The path another host's launcher is given for its (unused) record, when the plant host's
/// starts it: its resolved scenario is named after it.
pub fn far_record_path(record: &Path, host: &str) -> PathBuf {
    record.with_extension(format!("{host}.mcap"))
}

/// Where a host's tunnel writes its figures (`encircle-tunnel --stats`), next to its launcher's
/// record path (`runs/r1.tunnel.json` for the plant's host, `runs/r1.u1.tunnel.json` for host
/// `u1`).
pub fn tunnel_stats_path(record: &Path) -> PathBuf {
    record.with_extension("tunnel.json")
}

/// The children of this side, in the order they start.
pub fn plan(scenario: &Scenario, side: &Side, o: &Options) -> Vec<ChildPlan> {
    let far = side.is_far();
    let host = side.host(scenario);
    let mut join = strings(&["--domain", &o.run_id, "--scenario", &path(&o.resolved)]);
    if let Side::Far(link) = side {
        join.extend(strings(&["--host", &link.name]));
    }
    let child = |role, args| joined(role, args, &join);
    let mut children = Vec::new();
    if !o.no_monitor && !far {
        children.push(ChildPlan {
            restart: Restart::Never(NoRestart::Recorder),
            ..child(Role::Monitor, monitor_args(o))
        });
    }
    let (agent_kills, plant_kills) = planned_kills(scenario);
    for (role, args) in agent_processes(scenario, host) {
        let uavs = match role {
            Role::Host(a, b) => a..b,
            Role::Agent(i) => i..i + 1,
            _ => 0..0,
        };
        let planned_kills = agent_kills[uavs.clone()].iter().sum();
        children.push(ChildPlan {
            uavs,
            planned_kills,
            ..child(role, args)
        });
    }
    if side.link().is_some() {
        let stats = path(&tunnel_stats_path(&o.record));
        children.push(ChildPlan {
            program: Program::Tunnel,
            ends_run: EndsRun::WhenDown,
            ..child(Role::Tunnel, strings(&["--stats", &stats]))
        });
    }
    if let Side::Near(link) = side {
        if link.start_hosts {
            children.extend(link.hosts.iter().map(|h| far_host(scenario, h, o)));
        }
    }
    // An external plant is the bench's: it is waited for, not started (launch::foreign).
    if !far && !scenario.plant.external {
        children.push(ChildPlan {
            planned_kills: plant_kills,
            ..plant(scenario, side, o, &join)
        });
    }
    children
}

/// A child that joins the run with `join`, expected to end with it and restartable.
fn joined(role: Role, args: Vec<String>, join: &[String]) -> ChildPlan {
    ChildPlan {
        role,
        program: Program::Encircle,
        args,
        join: join.to_vec(),
        start: Start::AtOnce,
        ends_run: EndsRun::Never,
        restart: Restart::OnCrash,
        uavs: 0..0,
        planned_kills: 0,
    }
}

/// The plant: the near side defers it until the far side is ready; a realtime plant resumes
/// the run's clock when restarted, a lockstep one cannot.
fn plant(scenario: &Scenario, side: &Side, o: &Options, join: &[String]) -> ChildPlan {
    ChildPlan {
        start: match side {
            Side::Near(_) => Start::WhenFarSideReady,
            _ => Start::AtOnce,
        },
        ends_run: EndsRun::WhenEnded,
        restart: if scenario.timing.mode == Mode::Lockstep {
            Restart::Never(NoRestart::LockstepPlant)
        } else {
            Restart::Resuming
        },
        ..joined(Role::Plant, plant_args(scenario, side, o), join)
    }
}

/// The recorder's arguments.
fn monitor_args(o: &Options) -> Vec<String> {
    let mut args = strings(&["monitor", "--quiet", "--record", &path(&o.record)]);
    args.extend(o.contract.iter().cloned());
    if !o.quiet {
        args.push("--progress".into());
    }
    args
}

/// The agent processes of host `host` (an index in `deploy.host`; the plant's, without hosts):
/// one per UAV, or (`agents_per_process` = K > 1) ⌈N/K⌉ agent hosts of K UAVs each, the last
/// one with the rest, each on the host of its first UAV (the scenario keeps them whole).
pub fn agent_processes(scenario: &Scenario, host: usize) -> Vec<(Role, Vec<String>)> {
    let n = scenario.swarm.n;
    let per = scenario.swarm.agents_per_process;
    let here = |i: usize| scenario.deploy.host_of(i) == host;
    if per <= 1 {
        (0..n)
            .filter(|&i| here(i))
            .filter(|i| !scenario.swarm.external_agents.contains(i))
            .map(|i| (Role::Agent(i), strings(&["agent", "--uav", &i.to_string()])))
            .collect()
    } else {
        (0..n)
            .step_by(per)
            .filter(|&a| here(a))
            .map(|a| {
                let b = (a + per).min(n);
                (
                    Role::Host(a, b),
                    strings(&["agent", "--uavs", &format!("{a}..{b}")]),
                )
            })
            .collect()
    }
}

/// The subscribers a tunnel keeps on its host's state service: its bridge's relay, and the
/// reader of its sim time and stamps.
pub const TUNNEL_STATE_READERS: usize = 2;

/// How many state subscribers the plant waits for before its first tick: one per agent process
/// of its host (the bench's external agents too), the recorder's, and the tunnel's. An external
/// plant is told the same number (docs/PROTOCOL.md).
pub fn expected_subscribers(scenario: &Scenario, side: &Side, o: &Options) -> usize {
    let agent_procs = agent_processes(scenario, side.host(scenario)).len();
    let external = scenario.swarm.external_agents.len();
    let tunnel = if side.link().is_some() {
        TUNNEL_STATE_READERS
    } else {
        0
    };
    agent_procs + external + usize::from(!o.no_monitor) + tunnel
}

/// The plant's arguments.
fn plant_args(scenario: &Scenario, side: &Side, o: &Options) -> Vec<String> {
    let expect = expected_subscribers(scenario, side, o);
    strings(&[
        "plant",
        "--expect-subscribers",
        &expect.to_string(),
        "--report",
        &path(&plant_report_path(&o.record)),
    ])
}

/// The launcher of another host, started by the plant host's (`deploy.start_far`), in the
/// host's `netns` if it names one. It joins the run by its `--run-id` and reads the same
/// resolved scenario. Its death leaves the run going (its UAVs go to failsafe, then are
/// removed); with `[supervisor] restart` it is started again, and its agents rejoin.
fn far_host(scenario: &Scenario, h: &FarHost, o: &Options) -> ChildPlan {
    let netns = &scenario.deploy.host[h.index].netns;
    let uavs = scenario.deploy.uavs_of(h.index, scenario.swarm.n);
    let crashes = (scenario.fault.iter())
        .filter(|f| f.kind() == FaultKind::HostCrash)
        .filter(|f| matches!(f.uav, UavSelect::One(u) if uavs.contains(&u)))
        .count() as u32;
    ChildPlan {
        role: Role::FarHost(h.index),
        program: if netns.is_empty() {
            Program::Encircle
        } else {
            Program::EncircleIn(netns.clone())
        },
        args: strings(&[
            "run",
            &path(&o.resolved),
            "--host",
            &h.name,
            "--quiet",
            "--run-id",
            &o.run_id,
            "--record",
            &path(&far_record_path(&o.record, &h.name)),
        ]),
        join: Vec::new(),
        start: Start::AtOnce,
        ends_run: EndsRun::Never,
        restart: Restart::OnCrash,
        uavs: uavs.first().map_or(0..0, |&u| u..u + 1),
        planned_kills: crashes,
    }
}

/// SIGKILLs of each process that the fault timeline plans: `(per UAV's agent, plant)`.
fn planned_kills(scenario: &Scenario) -> (Vec<u32>, u32) {
    let mut agents = vec![0; scenario.swarm.n];
    let mut plant = 0;
    for f in &scenario.fault {
        match (f.kind(), f.uav) {
            (FaultKind::AgentCrash, UavSelect::One(i)) if i < agents.len() => agents[i] += 1,
            (FaultKind::PlantCrash, _) => plant += 1,
            _ => {}
        }
    }
    (agents, plant)
}

fn strings(args: &[&str]) -> Vec<String> {
    args.iter().map(|a| a.to_string()).collect()
}

fn path(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

#[cfg(test)]
mod tests {
    use super::*;
    use encircle_runtime::scenario::ScenarioSource;

    fn scenario(text: &str, sets: &[&str]) -> Scenario {
        let mut s = ScenarioSource::from_str("t.toml", text).unwrap();
        for set in sets {
            s.set(set).unwrap();
        }
        s.load().unwrap()
    }

    fn options() -> Options {
        Options {
            run_id: "r1".into(),
            record: PathBuf::from("runs/r1.mcap"),
            resolved: PathBuf::from("runs/r1.toml"),
            contract: Vec::new(),
            quiet: true,
            no_monitor: false,
        }
    }

    fn roles(plan: &[ChildPlan]) -> Vec<Role> {
        plan.iter().map(|c| c.role).collect()
    }

    const JOIN: [&str; 4] = ["--domain", "r1", "--scenario", "runs/r1.toml"];

    #[test]
    fn the_paper_case_is_a_recorder_three_agents_and_a_plant() {
        let s = ScenarioSource::builtin().load().unwrap();
        let side = Side::of(&s, None).unwrap();
        assert_eq!(side, Side::Single);
        let p = plan(&s, &side, &options());
        use Role::*;
        assert_eq!(roles(&p), [Monitor, Agent(0), Agent(1), Agent(2), Plant]);
        assert_eq!(
            p[0].argv(false),
            strings(&["monitor", "--quiet", "--record", "runs/r1.mcap"])
                .into_iter()
                .chain(strings(&JOIN))
                .collect::<Vec<_>>()
        );
        assert_eq!(&p[2].argv(false)[..3], ["agent", "--uav", "1"]);
        assert_eq!(&p[2].argv(false)[3..], JOIN);
        assert_eq!(p[2].uavs, 1..2);
        // The plant waits for three agents and the recorder; it ends the run; only it resumes.
        let plant = &p[4];
        assert_eq!(
            plant.args,
            strings(&[
                "plant",
                "--expect-subscribers",
                "4",
                "--report",
                "runs/r1.plant.json"
            ])
        );
        assert_eq!(plant.ends_run, EndsRun::WhenEnded);
        assert_eq!(plant.start, Start::AtOnce);
        // The built-in case is lockstep: its plant cannot resume.
        assert_eq!(plant.restart, Restart::Never(NoRestart::LockstepPlant));
        assert_eq!(p[0].restart, Restart::Never(NoRestart::Recorder));
        assert!(p[..4].iter().all(|c| c.ends_run == EndsRun::Never));
        assert!(p.iter().all(|c| c.program == Program::Encircle));
    }

    #[test]
    fn a_realtime_plant_restarts_with_resume_before_its_join_arguments() {
        let s = scenario("[timing]\nmode = \"realtime\"\n", &[]);
        let plant = plan(&s, &Side::Single, &options()).pop().unwrap();
        assert_eq!(plant.restart, Restart::Resuming);
        let argv = plant.argv(true);
        assert_eq!(argv[5], "--resume");
        assert_eq!(&argv[6..], JOIN);
        assert!(!plant.argv(false).contains(&"--resume".to_string()));
    }

    #[test]
    fn contract_flags_progress_and_no_monitor_shape_the_recorder_and_the_plant() {
        let s = ScenarioSource::builtin().load().unwrap();
        let o = Options {
            contract: strings(&["--check", "--max-misses", "0"]),
            quiet: false,
            ..options()
        };
        let p = plan(&s, &Side::Single, &o);
        assert_eq!(
            &p[0].args[4..],
            strings(&["--check", "--max-misses", "0", "--progress"])
        );
        let o = Options {
            no_monitor: true,
            ..options()
        };
        let p = plan(&s, &Side::Single, &o);
        assert!(!roles(&p).contains(&Role::Monitor));
        assert_eq!(p.last().unwrap().args[2], "3", "three agents, no recorder");
    }

    #[test]
    fn agent_hosts_share_the_uavs_and_their_planned_kills() {
        let s = scenario(
            "[swarm]\nn = 5\nagents_per_process = 2\n[plant]\ninitial = []\n[timing]\nmode = \"realtime\"\n\
             [[fault]]\nat = 5.0\nuav = 3\nkind = \"agent_crash\"\n",
            &[],
        );
        let p = plan(&s, &Side::Single, &options());
        use Role::*;
        assert_eq!(
            roles(&p),
            [Monitor, Host(0, 2), Host(2, 4), Host(4, 5), Plant]
        );
        assert_eq!(&p[2].args, &strings(&["agent", "--uavs", "2..4"]));
        assert_eq!(p[3].uavs, 4..5);
        assert_eq!(
            p.iter().map(|c| c.planned_kills).collect::<Vec<_>>(),
            [0, 0, 1, 0, 0]
        );
        // Three hosts and the recorder.
        assert_eq!(p[4].args[2], "4");
        // An injected crash of UAV 3 hits its host; of the plant, the plant.
        let hit: Vec<Role> = p
            .iter()
            .filter(|c| c.hit_by(KillTarget::Uav(3)))
            .map(|c| c.role)
            .collect();
        assert_eq!(hit, [Host(2, 4)]);
        assert!(p[4].hit_by(KillTarget::Plant) && !p[2].hit_by(KillTarget::Plant));
    }

    #[test]
    fn timeline_crashes_are_planned_kills() {
        let s = scenario(
            "[swarm]\nn = 3\n[timing]\nmode = \"realtime\"\nduration = 30.0\n\
             [[fault]]\nat = 5.0\nuav = 1\nkind = \"agent_crash\"\n\
             [[fault]]\nat = 6.0\nuav = 1\nkind = \"agent_stall\"\nduration = 1.0\n\
             [[fault]]\nat = 8.0\nkind = \"plant_crash\"\n",
            &[],
        );
        assert_eq!(planned_kills(&s), (vec![0, 1, 0], 1));
        let p = plan(&s, &Side::Single, &options());
        let kills: Vec<(Role, u32)> = p.iter().map(|c| (c.role, c.planned_kills)).collect();
        use Role::*;
        assert_eq!(
            kills,
            [
                (Monitor, 0),
                (Agent(0), 0),
                (Agent(1), 1),
                (Agent(2), 0),
                (Plant, 1)
            ]
        );
    }

    const LINK: &str = "[timing]\nmode = \"realtime\"\n[deploy]\nfar_agents = [1, 2]\n";

    #[test]
    fn the_near_side_runs_the_near_agents_a_tunnel_the_far_side_and_a_deferred_plant() {
        let s = scenario(LINK, &["deploy.connect_timeout=2"]);
        let side = Side::of(&s, None).unwrap();
        let Side::Near(link) = &side else {
            panic!("{side:?}")
        };
        assert_eq!(link.connect_timeout, Duration::from_secs(2));
        assert_eq!((link.name.as_str(), link.agents), ("near", 1));
        assert_eq!(
            link.hosts,
            [super::FarHost {
                index: 1,
                name: "far".into(),
                uav: 1
            }]
        );
        let p = plan(&s, &side, &options());
        use Role::*;
        assert_eq!(roles(&p), [Monitor, Agent(0), Tunnel, FarHost(1), Plant]);
        let (tunnel, far, plant) = (&p[2], &p[3], &p[4]);
        assert_eq!(tunnel.program, Program::Tunnel);
        assert_eq!(tunnel.args, ["--stats", "runs/r1.tunnel.json"]);
        assert_eq!(tunnel.join, JOIN);
        assert_eq!(tunnel.ends_run, EndsRun::WhenDown);
        // A host that dies leaves the run going, and comes back with restarts on.
        assert_eq!(far.ends_run, EndsRun::Never);
        assert_eq!(far.restart, Restart::OnCrash);
        assert!(far.join.is_empty());
        assert_eq!(
            far.argv(false),
            strings(&[
                "run",
                "runs/r1.toml",
                "--host",
                "far",
                "--quiet",
                "--run-id",
                "r1",
                "--record",
                "runs/r1.far.mcap"
            ])
        );
        // One near agent, the recorder and the tunnel's two readers.
        assert_eq!(plant.args[2], "4");
        assert_eq!(plant.start, Start::WhenFarSideReady);
        // Without start_far, or with --host of the plant's host, the other hosts are someone
        // else's; in a namespace, `ip netns exec`.
        let s2 = scenario(LINK, &["deploy.start_far=false"]);
        let side2 = Side::of(&s2, None).unwrap();
        assert!(!roles(&plan(&s2, &side2, &options())).contains(&FarHost(1)));
        let alone = Side::of(&s, Some("near")).unwrap();
        assert!(!roles(&plan(&s, &alone, &options())).contains(&FarHost(1)));
        let s3 = scenario(LINK, &["deploy.netns=\"ns1\""]);
        let far = plan(&s3, &side, &options())[3].clone();
        assert_eq!(far.program, Program::EncircleIn("ns1".into()));
        assert!(Side::of(&s, Some("nope"))
            .unwrap_err()
            .contains("\"near\", \"far\""));
    }

    #[test]
    fn another_host_runs_its_agents_and_a_tunnel_joined_with_its_name() {
        let s = scenario(LINK, &[]);
        let side = Side::of(&s, Some("far")).unwrap();
        assert!(side.is_far());
        let p = plan(&s, &side, &options());
        use Role::*;
        assert_eq!(roles(&p), [Agent(1), Agent(2), Tunnel]);
        for c in &p {
            assert_eq!(&c.join[4..], ["--host", "far"], "{c:?}");
        }
    }

    const HOSTS: &str = "[timing]\nmode = \"lockstep\"\n[swarm]\nn = 6\nagents_per_process = 2\n\
        [plant]\ninitial = []\n\
        [[deploy.host]]\nname = \"sim\"\nplant = true\nendpoint = \"tcp/127.0.0.1:7447\"\n\
        [[deploy.host]]\nname = \"a\"\nagents = [2, 3]\n\
        [[deploy.host]]\nname = \"b\"\nagents = [4, 5]\n\
        [[fault]]\nat = 5.0\nuav = 5\nkind = \"host_crash\"\n";

    #[test]
    fn the_plant_host_starts_every_other_host_and_each_runs_its_agent_hosts() {
        use Role::*;
        let s = scenario(HOSTS, &[]);
        let side = Side::of(&s, None).unwrap();
        let p = plan(&s, &side, &options());
        assert_eq!(
            roles(&p),
            [Monitor, Host(0, 2), Tunnel, FarHost(1), FarHost(2), Plant]
        );
        // Host b's crash is planned: its launcher's SIGKILL is no failure.
        assert_eq!((p[3].planned_kills, p[4].planned_kills), (0, 1));
        assert!(p[4].hit_by(KillTarget::Host(2)) && !p[4].hit_by(KillTarget::Uav(4)));
        let b = Side::of(&s, Some("b")).unwrap();
        assert_eq!(roles(&plan(&s, &b, &options())), [Host(4, 6), Tunnel]);
        assert_eq!(b.link().unwrap().agents, 1);
    }

    #[test]
    fn an_external_plant_is_not_started_and_external_agents_are_left_to_the_bench() {
        use Role::*;
        let s = scenario("", &["plant.external=true"]);
        let p = plan(&s, &Side::Single, &options());
        assert_eq!(roles(&p), [Monitor, Agent(0), Agent(1), Agent(2)]);
        assert_eq!(expected_subscribers(&s, &Side::Single, &options()), 4);
        let s = scenario("", &["swarm.external_agents=[1]"]);
        let p = plan(&s, &Side::Single, &options());
        assert_eq!(roles(&p), [Monitor, Agent(0), Agent(2), Plant]);
        // The plant still waits for the bench's agent 1.
        let plant = p.last().unwrap();
        assert_eq!(plant.args[1..3], strings(&["--expect-subscribers", "4"]));
    }
}
