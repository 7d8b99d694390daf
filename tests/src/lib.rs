//! Helpers for the black-box tests: start `encircle` as a real OS process with a unique run id,
//! bound its time, end everything it started, and read its record back through the record's own
//! message types.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub use encircle_record::{FaultEvent, Message, Parser, SetpointMsg, StateMsg, Summary, UavRef};
use encircle_runtime::service::Domain;

/// The `encircle` binary built with the tests (`ENCIRCLE_BIN` overrides).
pub fn encircle_bin() -> PathBuf {
    if let Ok(p) = std::env::var("ENCIRCLE_BIN") {
        return p.into();
    }
    // target/<profile>/deps/<test>-<hash> → target/<profile>/encircle
    let exe = std::env::current_exe().expect("current exe");
    let dir = exe.parent().and_then(Path::parent).expect("target dir");
    let bin = dir.join("encircle");
    assert!(
        bin.exists(),
        "{} is missing: build the workspace first (cargo test --workspace builds it)",
        bin.display()
    );
    bin
}

/// The workspace root (for `scenarios/`).
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace")
        .to_path_buf()
}

/// A run id no other test, and no other test process, uses.
pub fn unique_run_id(tag: &str) -> String {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    format!(
        "t-{tag}-{}-{}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    )
}

/// A scratch directory for one test, removed on drop.
pub struct Scratch(pub PathBuf);

impl Scratch {
    pub fn new(tag: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("encircle-{}", unique_run_id(tag)));
        std::fs::create_dir_all(&dir).expect("scratch dir");
        Self(dir)
    }
    pub fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A launched `encircle` process. Dropping it kills it (its children die with it) and removes the
/// run's shared-memory files.
pub struct Launched {
    child: Option<Child>,
    pub run_id: String,
}

impl Launched {
    pub fn start(run_id: &str, args: &[&str]) -> Self {
        Self::spawn(run_id, args, true)
    }

    fn spawn(run_id: &str, args: &[&str], with_run_id: bool) -> Self {
        let mut cmd = Command::new(encircle_bin());
        cmd.args(args);
        if with_run_id {
            cmd.arg("--run-id").arg(run_id);
        }
        let child = cmd
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start encircle");
        Self {
            child: Some(child),
            run_id: run_id.into(),
        }
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().map(Child::id).unwrap_or(0)
    }

    /// Whether the process has ended.
    pub fn has_ended(&mut self) -> bool {
        self.child
            .as_mut()
            .is_none_or(|c| matches!(c.try_wait(), Ok(Some(_))))
    }

    /// Waits for the process to end, at most `limit`; kills it and panics past that. Its output
    /// is read while it runs, so that a long summary cannot fill the pipe and block it.
    pub fn finish(mut self, limit: Duration) -> Output {
        let child = self.child.take().expect("a child");
        output_within(child, limit, &format!("encircle {}", self.run_id))
    }
}

impl Drop for Launched {
    fn drop(&mut self) {
        if let Some(c) = self.child.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
        if !self.run_id.is_empty() {
            for key in domain_keys(&self.run_id) {
                Domain::remove_files(&key);
            }
        }
    }
}

/// The keys of every domain of run `run_id` on this machine: its own, and those of its other
/// hosts (`<run id>.<host>`, each named in its run directory's key file).
pub fn domain_keys(run_id: &str) -> Vec<String> {
    let hosts = format!("{run_id}.");
    let mut keys = vec![run_id.to_string(), Domain::far_key(run_id)];
    for f in encircle_runtime::sweep::survey(encircle_runtime::sweep::GRACE).found {
        if let Some(k) = f.key.filter(|k| k.starts_with(&hosts) && !keys.contains(k)) {
            keys.push(k);
        }
    }
    keys
}

/// The `/dev/shm` files of every domain of run `run_id` ([`domain_keys`]).
pub fn run_shm_files(run_id: &str) -> usize {
    domain_keys(run_id).iter().map(|k| shm_files(k)).sum()
}

/// A run started by [`start_run`]: its scratch directory (removed on drop), record path, run id,
/// and the launcher.
pub struct TestRun {
    pub scratch: Scratch,
    pub record: PathBuf,
    pub id: String,
    pub run: Launched,
}

/// Starts `encircle run --mode MODE --duration SECONDS EXTRA… --record <scratch>/run.mcap` with a
/// unique run id.
pub fn start_run(tag: &str, mode: &str, seconds: &str, extra: &[&str]) -> TestRun {
    let scratch = Scratch::new(tag);
    let record = scratch.path("run.mcap");
    let id = unique_run_id(tag);
    let mut args = vec!["run", "--mode", mode, "--duration", seconds];
    args.extend_from_slice(extra);
    let record_arg = record.to_string_lossy().into_owned();
    args.extend_from_slice(&["--record", &record_arg]);
    let run = Launched::start(&id, &args);
    TestRun {
        scratch,
        record,
        id,
        run,
    }
}

/// Runs `encircle ARGS --run-id ID` to the end (bounded by `limit`).
pub fn run_encircle(run_id: &str, args: &[&str], limit: Duration) -> Output {
    Launched::start(run_id, args).finish(limit)
}

/// Runs `encircle ARGS` against the existing run `run_id` (such as `inject --domain ID …`), to the
/// end, bounded by `limit`. Unlike [`run_encircle`], it adds no `--run-id`, and it leaves the
/// run's files alone.
pub fn run_against(run_id: &str, args: &[&str], limit: Duration) -> Output {
    let mut l = Launched::spawn(run_id, args, false);
    // Not our run to clean up.
    l.run_id.clear();
    l.finish(limit)
}

/// Starts `encircle ARGS` against the existing run `run_id` (a bench's process, such as `plant
/// --domain ID …`) without waiting for it. Dropping it kills it; it leaves the run's files alone.
pub fn start_against(run_id: &str, args: &[&str]) -> Launched {
    let mut l = Launched::spawn(run_id, args, false);
    l.run_id.clear();
    l
}

/// Waits (at most 30 s) for the file `path` to exist, and returns its text.
pub fn wait_for_file(path: &Path) -> String {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Ok(text) = std::fs::read_to_string(path) {
            if !text.is_empty() {
                return text;
            }
        }
        assert!(
            Instant::now() < deadline,
            "{} never appeared",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// `encircle report RECORD --format csv`: the per-tick table of a record.
pub fn report_csv(record: &Path) -> String {
    let out = Command::new(encircle_bin())
        .args(["report", &record.to_string_lossy(), "--format", "csv"])
        .output()
        .expect("encircle report");
    assert!(out.status.success(), "{}", text(&out));
    String::from_utf8(out.stdout).expect("csv is text")
}

/// The Python interpreter of the bench tests, with iceoryx2 and the working tree's `encircle`
/// package: see [`python_with`].
pub fn bench_python() -> String {
    python_with(
        "iceoryx2, encircle",
        "iceoryx2==0.10.0 ./python",
        "the Python bench",
    )
}

/// The interpreter of the tests that run Python: `ENCIRCLE_PYTHON` if set, else the
/// workspace's `.venv/bin/python` if there is one (the README's set-up command makes it), else
/// `python3`.
pub fn python_interpreter() -> String {
    if let Ok(py) = std::env::var("ENCIRCLE_PYTHON") {
        return py;
    }
    let venv = workspace().join(".venv/bin/python");
    if venv.exists() {
        return venv.to_string_lossy().into_owned();
    }
    "python3".into()
}

/// The interpreter of [`python_interpreter`], which must import `modules`: a test that cannot
/// import them fails, naming the command that installs them (`pip install {install}`), because
/// a test that did not run must never be reported as passed.
pub fn python_with(modules: &str, install: &str, what: &str) -> String {
    let py = python_interpreter();
    let probe = py_command(&py)
        .args(["-c", &format!("import {modules}")])
        .output();
    let missing = match probe {
        Ok(o) if o.status.success() => return py,
        Ok(o) => String::from_utf8_lossy(&o.stderr).into_owned(),
        Err(e) => format!("{py} did not start: {e}"),
    };
    panic!(
        "{py} cannot import {modules}, so {what} cannot be tested. Make the tests' venv with \
         `python3 -m venv .venv && .venv/bin/pip install -r python/requirements-test.txt ./python` \
         (from the workspace's root; this test needs `pip install {install}`), or set \
         ENCIRCLE_PYTHON to an interpreter that has them. {missing}"
    );
}

/// `py` with the working tree's package first on its path.
pub fn py_command(py: &str) -> Command {
    let mut cmd = Command::new(py);
    cmd.env("PYTHONPATH", workspace().join("python"));
    cmd
}

pub fn text(o: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// One state message, as read from the record.
#[derive(Debug, Clone, Copy)]
pub struct StateRow {
    pub t: f64,
    pub tick: u64,
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
    pub flags: u64,
}

/// What a test reads back from a record.
#[derive(Debug, Default)]
pub struct RecordData {
    /// Per UAV, in tick order.
    pub states: Vec<Vec<StateRow>>,
    /// Per UAV: (tick, kind, solve_ns) of every setpoint.
    pub setpoints: Vec<Vec<(u64, String, u64)>>,
    /// Per UAV: the command of every setpoint.
    pub cmds: Vec<Vec<[f64; 2]>>,
    /// Target (t, x, y, vx, vy), in tick order.
    pub target: Vec<(f64, f64, f64, f64, f64)>,
    pub summary: Option<Summary>,
}

fn per_uav<T: Clone>(v: &mut Vec<Vec<T>>, i: usize) -> &mut Vec<T> {
    if v.len() <= i {
        v.resize(i + 1, Vec::new());
    }
    &mut v[i]
}

/// Reads a record with the `mcap` crate, through the record's own message types
/// (`encircle_record::Message`); every channel must be JSON with a JSON schema.
pub fn read_record(path: &Path) -> RecordData {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut data = RecordData::default();
    let mut parser = Parser::default();
    for msg in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let msg = msg.expect("a readable message");
        assert_eq!(msg.channel.message_encoding, "json");
        assert_eq!(
            msg.channel.schema.as_ref().map(|s| s.encoding.as_str()),
            Some("jsonschema")
        );
        let topic = msg.channel.topic.as_str();
        let m = parser
            .parse(topic, &msg.data)
            .unwrap_or_else(|e| panic!("{topic}: not a message of its channel: {e}"));
        match m {
            Message::States(all) => {
                for (i, s) in all.into_iter().enumerate() {
                    per_uav(&mut data.states, i).push(StateRow {
                        t: s.t,
                        tick: s.tick,
                        x: s.x,
                        y: s.y,
                        vx: s.vx,
                        vy: s.vy,
                        flags: u64::from(s.flags),
                    });
                }
            }
            Message::Setpoints(all) => {
                for (i, sp) in all {
                    per_uav(&mut data.cmds, i).push(sp.cmd);
                    let row = (sp.tick, sp.kind.into_owned(), sp.solve_ns);
                    per_uav(&mut data.setpoints, i).push(row);
                }
            }
            Message::Target(t) => data.target.push((t.t, t.x, t.y, t.vx, t.vy)),
            Message::Summary(s) => data.summary = Some(*s),
            _ => {}
        }
    }
    if data.cmds.len() < data.setpoints.len() {
        data.cmds.resize(data.setpoints.len(), Vec::new());
    }
    data
}

/// Settle times and final errors, computed from the recorded positions and velocities only
/// (docs/ARCHITECTURE.md §4.5), independently of the recorder's own metrics.
#[derive(Debug, Clone)]
pub struct Convergence {
    /// Per UAV, over the whole run: the closest approach to the target, m.
    pub min_r: Vec<f64>,
    /// Over the ticks from `after` on: the largest |r − R_D| and the largest |gap − 2π/N|.
    pub late_r_err: f64,
    pub late_gap_err: f64,
    pub settle_r: Vec<Option<f64>>,
    pub settle_phidot: Vec<Option<f64>>,
    pub settle_gaps: Option<f64>,
    pub final_r_err: Vec<f64>,
    pub final_phidot_err: Vec<f64>,
    pub final_gap_err: f64,
}

impl Convergence {
    /// The paper case's convergence: every UAV's radius settles within 15 s and its angular speed
    /// within 10 s, the gaps within 20 s; the final radius and angular-speed errors are at most
    /// `final_tol`, the final gap error at most `gap_tol`.
    pub fn assert_paper_case(&self, final_tol: f64, gap_tol: f64) {
        for i in 0..self.settle_r.len() {
            let sr = self.settle_r[i].expect("radius settles");
            let sw = self.settle_phidot[i].expect("angular speed settles");
            assert!(sr <= 15.0, "UAV {i} radius settles at {sr} s");
            assert!(sw <= 10.0, "UAV {i} angular speed settles at {sw} s");
            let (er, ew) = (self.final_r_err[i], self.final_phidot_err[i]);
            assert!(er <= final_tol, "UAV {i} final radius error {er}");
            assert!(ew <= final_tol, "UAV {i} final φ̇ error {ew}");
        }
        let sg = self.settle_gaps.expect("gaps settle");
        assert!(sg <= 20.0, "gaps settle at {sg} s");
        let eg = self.final_gap_err;
        assert!(eg <= gap_tol, "final gap error {eg}");
    }

    /// What a bench's own plant or controller must reach in the paper case: every final radius
    /// error under 0.02 m, the final gap error under 0.03 rad, and the gaps settled.
    pub fn assert_bench_converged(&self) {
        let r = &self.final_r_err;
        assert!(r.iter().all(|e| *e < 0.02), "final radius errors {r:?}");
        let g = self.final_gap_err;
        assert!(g < 0.03, "final gap error {g}");
        assert!(self.settle_gaps.is_some(), "the gaps never settled");
    }
}

pub fn convergence(data: &RecordData, r_d: f64, phi_d: f64) -> Convergence {
    let t_end = data
        .states
        .first()
        .and_then(|s| s.last())
        .map(|r| r.t)
        .unwrap_or(0.0);
    convergence_after(data, r_d, phi_d, t_end / 2.0)
}

/// As [`convergence`], with the "late" bounds taken over t ≥ `late_from`.
pub fn convergence_after(data: &RecordData, r_d: f64, phi_d: f64, late_from: f64) -> Convergence {
    let n = data.states.len();
    let ticks = data.states.iter().map(Vec::len).min().unwrap_or(0);
    assert!(ticks > 0, "no state in the record");
    let mut min_r = vec![f64::INFINITY; n];
    let (mut late_r_err, mut late_gap_err) = (0.0f64, 0.0f64);
    let mut last_bad_r = vec![None::<usize>; n];
    let mut last_bad_w = vec![None::<usize>; n];
    let mut last_bad_gap = None::<usize>;
    let (mut fr, mut fw, mut fg) = (vec![0.0; n], vec![0.0; n], 0.0);
    for k in 0..ticks {
        let (tx, ty, tvx, tvy) = data
            .target
            .get(k)
            .map(|t| (t.1, t.2, t.3, t.4))
            .unwrap_or_default();
        let mut phis = Vec::with_capacity(n);
        for i in 0..n {
            let s = data.states[i][k];
            let (dx, dy) = (s.x - tx, s.y - ty);
            let r = dx.hypot(dy);
            let w = (dx * (s.vy - tvy) - dy * (s.vx - tvx)) / (r * r);
            let (er, ew) = ((r - r_d).abs(), (w - phi_d).abs());
            if er >= 0.05 {
                last_bad_r[i] = Some(k);
            }
            if ew >= 0.01 {
                last_bad_w[i] = Some(k);
            }
            fr[i] = er;
            fw[i] = ew;
            min_r[i] = min_r[i].min(r);
            if s.t >= late_from {
                late_r_err = late_r_err.max(er);
            }
            phis.push(dy.atan2(dx));
        }
        phis.sort_by(f64::total_cmp);
        let want = std::f64::consts::TAU / n as f64;
        let mut worst: f64 = 0.0;
        for j in 0..n {
            let next = if j + 1 < n {
                phis[j + 1]
            } else {
                phis[0] + std::f64::consts::TAU
            };
            worst = worst.max((next - phis[j] - want).abs());
        }
        if worst >= 0.05 {
            last_bad_gap = Some(k);
        }
        if data.states[0][k].t >= late_from {
            late_gap_err = late_gap_err.max(worst);
        }
        fg = worst;
    }
    let t_of = |i: usize, bad: Option<usize>| -> Option<f64> {
        match bad {
            None => Some(data.states[i][0].t),
            Some(k) if k + 1 < ticks => Some(data.states[i][k + 1].t),
            Some(_) => None,
        }
    };
    Convergence {
        min_r,
        late_r_err,
        late_gap_err,
        settle_r: (0..n).map(|i| t_of(i, last_bad_r[i])).collect(),
        settle_phidot: (0..n).map(|i| t_of(i, last_bad_w[i])).collect(),
        settle_gaps: t_of(0, last_bad_gap),
        final_r_err: fr,
        final_phidot_err: fw,
        final_gap_err: fg,
    }
}

/// The pids and command lines of the processes whose command line mentions `needle`.
pub fn processes_with(needle: &str) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    let Ok(dir) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in dir.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(raw) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let cmd = String::from_utf8_lossy(&raw).replace('\0', " ");
        if cmd.contains(needle) {
            out.push((pid, cmd.trim().to_string()));
        }
    }
    out
}

/// Files of run `run_id` left in `/dev/shm`.
pub fn shm_files(run_id: &str) -> usize {
    let prefix = Domain::prefix_for(run_id);
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
                .count()
        })
        .unwrap_or(0)
}

/// Waits (at most 20 s) until the five processes of run `id` are up; returns them.
pub fn wait_for_run(id: &str) -> Vec<(u32, String)> {
    wait_for_processes(id, 5)
}

/// Waits (at most 30 s) until `count` processes of run `id` are up; returns what it saw.
pub fn wait_for_processes(id: &str, count: usize) -> Vec<(u32, String)> {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let seen = processes_with(&format!("--domain {id}"));
        if seen.len() >= count || Instant::now() > deadline {
            return seen;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// SIGKILLs the process of run `id` whose command line contains `role`, `after` the run is up.
pub fn sigkill_after(id: &str, role: &str, after: Duration) {
    let pid = pid_of(id, role);
    std::thread::sleep(after);
    // SAFETY: kill(2) only sends a signal; `pid` is a process of this test's own run.
    unsafe {
        libc::kill(pid as i32, libc::SIGKILL);
    }
}

/// The pid of the process of run `id` whose command line contains `role`, once the run is up.
pub fn pid_of(id: &str, role: &str) -> u32 {
    let seen = wait_for_run(id);
    seen.iter()
        .find(|(_, c)| c.contains(role))
        .map(|(p, _)| *p)
        .unwrap_or_else(|| panic!("{role} not among {seen:?}"))
}

/// Every message of a record, as (topic, message), in file order, read with the `mcap` crate's
/// linear reader and parsed through the record's own message types
/// (`encircle_record::Message`). It stops at the first unreadable record: for a file whose writer
/// was killed, that is the truncated tail. A readable message that does not parse as its
/// channel's type is a failure. Returns the messages and whether the whole file was readable.
pub fn read_messages(path: &Path) -> (Vec<(String, Message)>, bool) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut out = Vec::new();
    let Ok(stream) = mcap::MessageStream::new(&bytes) else {
        return (out, false);
    };
    let mut parser = Parser::default();
    for msg in stream {
        match msg {
            Ok(msg) => {
                let topic = msg.channel.topic.clone();
                let m = parser
                    .parse(&topic, &msg.data)
                    .unwrap_or_else(|e| panic!("{topic}: not a message of its channel: {e}"));
                out.push((topic, m));
            }
            Err(_) => return (out, false),
        }
    }
    (out, true)
}

/// UAV `i`'s entries of the `/swarm/state` messages, in file order.
pub fn states_of(msgs: &[(String, Message)], i: usize) -> impl Iterator<Item = &StateMsg> + '_ {
    msgs.iter().filter_map(move |(_, m)| match m {
        Message::States(all) => all.get(i),
        _ => None,
    })
}

/// UAV `i`'s setpoints of the `/swarm/setpoint` messages, in file order.
pub fn setpoints_of(
    msgs: &[(String, Message)],
    i: usize,
) -> impl Iterator<Item = &SetpointMsg> + '_ {
    msgs.iter()
        .flat_map(move |(_, m)| match m {
            Message::Setpoints(all) => all.as_slice(),
            _ => &[],
        })
        .filter_map(move |(j, s)| (*j == i).then_some(s))
}

/// The `/fault` messages, in file order.
pub fn faults_of(msgs: &[(String, Message)]) -> impl Iterator<Item = &FaultEvent> + '_ {
    msgs.iter().filter_map(|(_, m)| match m {
        Message::Fault(e) => Some(e.as_ref()),
        _ => None,
    })
}

/// The summary `encircle run --json` printed on its standard output (a serialised [`Summary`]).
pub fn json_summary(out: &Output) -> Summary {
    serde_json::from_str::<Summary>(&String::from_utf8_lossy(&out.stdout))
        .unwrap_or_else(|e| panic!("--json summary: {e}: {}", text(out)))
}

/// Formation errors over sample indices `range` of a record (docs/ARCHITECTURE.md §4.5), over the UAVs in
/// `members` only: the largest |r − R_D|, |φ̇ − φ_D| and |gap − 2π/|members||.
pub fn window_errors(
    data: &RecordData,
    members: &[usize],
    range: std::ops::Range<usize>,
    r_d: f64,
    phi_d: f64,
) -> (f64, f64, f64) {
    let (mut er, mut ew, mut eg) = (0.0f64, 0.0f64, 0.0f64);
    for k in range {
        let Some(&(_, tx, ty, tvx, tvy)) = data.target.get(k) else {
            break;
        };
        let mut phis = Vec::with_capacity(members.len());
        for &i in members {
            let Some(s) = data.states[i].get(k) else {
                continue;
            };
            let (dx, dy) = (s.x - tx, s.y - ty);
            let r = dx.hypot(dy);
            let w = (dx * (s.vy - tvy) - dy * (s.vx - tvx)) / (r * r);
            er = er.max((r - r_d).abs());
            ew = ew.max((w - phi_d).abs());
            phis.push(dy.atan2(dx));
        }
        eg = eg.max(gap_error(&mut phis));
    }
    (er, ew, eg)
}

/// The largest |gap − 2π/n| between the angle-sorted `phis`.
pub fn gap_error(phis: &mut [f64]) -> f64 {
    let n = phis.len();
    if n < 2 {
        return 0.0;
    }
    phis.sort_by(f64::total_cmp);
    let want = std::f64::consts::TAU / n as f64;
    (0..n)
        .map(|j| {
            let next = if j + 1 < n {
                phis[j + 1]
            } else {
                phis[0] + std::f64::consts::TAU
            };
            (next - phis[j] - want).abs()
        })
        .fold(0.0, f64::max)
}

/// The first sample index from which the gaps between `members` stay within `tol` of 2π/n up to
/// (not including) `end`; `None` if they are out of it at `end − 1`.
pub fn gaps_settle(
    data: &RecordData,
    members: &[usize],
    start: usize,
    end: usize,
    tol: f64,
) -> Option<usize> {
    let mut settled = None;
    for k in start..end {
        let Some(&(_, tx, ty, _, _)) = data.target.get(k) else {
            break;
        };
        let mut phis: Vec<f64> = members
            .iter()
            .filter_map(|&i| data.states[i].get(k))
            .map(|s| (s.y - ty).atan2(s.x - tx))
            .collect();
        if gap_error(&mut phis) < tol {
            settled.get_or_insert(k);
        } else {
            settled = None;
        }
    }
    settled
}

/// The processes of one hand-assembled run: killed on drop, and the run's files removed.
pub struct Run {
    pub id: String,
    children: Vec<(String, Child)>,
}

impl Run {
    pub fn new(tag: &str) -> Self {
        Self {
            id: unique_run_id(tag),
            children: Vec::new(),
        }
    }

    pub fn spawn(&mut self, role: &str, mut cmd: Command) {
        let child = cmd
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("start {role}: {e}"));
        self.children.push((role.into(), child));
    }

    /// Like [`Run::spawn`], with its stderr collected as it comes, into the returned buffer.
    pub fn spawn_watched(&mut self, role: &str, cmd: Command) -> Arc<Mutex<String>> {
        self.spawn(role, cmd);
        let pipe = self.children.last_mut().unwrap().1.stderr.take().unwrap();
        let buffer = Arc::new(Mutex::new(String::new()));
        let sink = Arc::clone(&buffer);
        std::thread::spawn(move || {
            for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                let mut b = sink.lock().unwrap();
                b.push_str(&line);
                b.push('\n');
            }
        });
        buffer
    }

    /// Waits for every process to end, at most `limit` in all; panics past it (the drop kills
    /// them). Returns each one's role and output.
    pub fn finish(&mut self, limit: Duration) -> Vec<(String, Output)> {
        let start = Instant::now();
        while self
            .children
            .iter_mut()
            .any(|(_, c)| matches!(c.try_wait(), Ok(None)))
        {
            assert!(
                start.elapsed() < limit,
                "run {} did not end within {limit:?}",
                self.id
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        self.children
            .drain(..)
            .map(|(role, c)| (role, c.wait_with_output().expect("output")))
            .collect()
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        for (_, c) in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
        Domain::remove_files(&self.id);
    }
}

/// Waits (at most 60 s) until `stderr`, collected by [`Run::spawn_watched`], holds `line`.
pub fn wait_for_line(stderr: &Arc<Mutex<String>>, line: &str) {
    let start = Instant::now();
    while !stderr.lock().unwrap().contains(line) {
        let said = stderr.lock().unwrap().clone();
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "never said {line:?}: {said}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits for `child` at most `limit`, reading its output while it runs (so that a long output
/// cannot fill the pipe and block it); past `limit` it kills it and panics, naming `what`.
pub fn output_within(child: Child, limit: Duration, what: &str) -> Output {
    let pid = child.id();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    match rx.recv_timeout(limit) {
        Ok(out) => out.expect("output"),
        Err(_) => {
            // SAFETY: kill(2) of a child of this process, still unreaped (its waiter holds it).
            unsafe {
                libc::kill(pid as i32, libc::SIGKILL);
            }
            panic!("{what} did not end within {limit:?}");
        }
    }
}
