//! `encircle replay`: a recorded lockstep run with faults, run again through the real launcher,
//! is identical to its record bit for bit; a changed controller parameter shows where it first
//! differs; a realtime record's states fed again to the controllers give its setpoints; a file
//! that is not a whole record is refused with an error that names it. One test at a time: the
//! realtime one needs the machine's cores.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Output;
use std::sync::Mutex;
use std::time::Duration;

use encircle_tests::{
    read_messages, run_encircle, text, unique_run_id, Message, Scratch, SetpointMsg, StateMsg,
};

/// 30 s of the paper's LMPC case under sensor noise on every UAV, a setpoint drop on every UAV
/// (one random stream shared by all: the draws must not depend on which setpoint arrives
/// first), and a state delay on one.
const SCENARIO: &str = r#"name = "replay-faults"
[timing]
mode = "lockstep"
duration = 30.0
[[fault]]
at = 5.0
duration = 5.0
kind = "sensor_noise"
sigma = 0.01
sigma_v = 0.01
seed = 3
[[fault]]
at = 12.0
duration = 5.0
uav = "all"
kind = "setpoint_drop"
probability = 0.2
seed = 7
[[fault]]
at = 20.0
duration = 5.0
uav = 1
kind = "state_delay"
delay = 0.03
jitter = 0.02
seed = 5
"#;

const LIMIT: Duration = Duration::from_secs(300);

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn lock() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn replay(id: &str, args: &[&str]) -> Output {
    let mut all = vec!["replay"];
    all.extend_from_slice(args);
    run_encircle(id, &all, LIMIT)
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Every UAV's states and setpoints of a record, in file order.
fn trace(record: &Path) -> (Vec<Vec<StateMsg>>, Vec<(usize, SetpointMsg)>) {
    let (msgs, whole) = read_messages(record);
    assert!(whole, "{} reads to its end", record.display());
    let (mut states, mut setpoints) = (Vec::new(), Vec::new());
    for (_, m) in msgs {
        match m {
            Message::States(s) => states.push(s),
            Message::Setpoints(s) => setpoints.extend(s),
            _ => {}
        }
    }
    (states, setpoints)
}

/// `name: value` of the line of `out` that starts with `  name: `.
fn line_value<'a>(out: &'a str, name: &str) -> &'a str {
    let prefix = format!("  {name}: ");
    out.lines()
        .find_map(|l| l.strip_prefix(prefix.as_str()))
        .unwrap_or_else(|| panic!("no `{name}:` line in {out}"))
}

#[test]
fn a_lockstep_run_with_faults_replays_identically_and_a_changed_gain_diverges() {
    let _guard = lock();
    let scratch = Scratch::new("replay");
    let scenario = scratch.path("faults.toml");
    std::fs::write(&scenario, SCENARIO).unwrap();
    let record = scratch.path("run.mcap");
    let (s, r) = (scenario.to_str().unwrap(), record.to_str().unwrap());
    let out = run_encircle(
        &unique_run_id("replay-rec"),
        &["run", s, "--quiet", "--record", r],
        LIMIT,
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        stdout(&out).contains("injected setpoint drops"),
        "{}",
        text(&out)
    );

    // The same scenario again: identical, and its temporary record is gone.
    let id = unique_run_id("replay-same");
    let out = replay(&id, &[r]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    assert!(
        stdout(&out).contains(": identical (3001 ticks, "),
        "{}",
        text(&out)
    );
    assert!(!std::env::temp_dir()
        .join(format!("encircle-replay-{id}"))
        .exists());

    // Rules judged from the replay's record: one kept, one impossible; --check exits 4 though
    // the replay is identical, and names the broken rule.
    let rules = scratch.path("rules.toml");
    std::fs::write(
        &rules,
        "[[expect]]\nname = \"r-safe\"\nalways = \"r_min\"\nat_least = 0.3\n\
         [[expect]]\nname = \"far-away\"\nalways = \"r_min\"\nat_least = 1000.0\n",
    )
    .unwrap();
    let out = replay(
        &unique_run_id("replay-rules"),
        &[r, "--expect", rules.to_str().unwrap(), "--check"],
    );
    let shown = stdout(&out);
    assert_eq!(out.status.code(), Some(4), "{}", text(&out));
    assert!(shown.contains(": identical ("), "{shown}");
    let status = |name: &str| {
        let line = shown.lines().find(|l| l.contains(&format!(" {name}: ")));
        line.unwrap_or_else(|| panic!("{name} in {shown}"))
            .split_whitespace()
            .next()
            .unwrap()
            .to_string()
    };
    assert_eq!(
        (status("r-safe"), status("far-away")),
        ("held".into(), "broken".into()),
        "{shown}"
    );

    // A changed gain: the first divergent tick and field, whose values are those of the two
    // records, and nothing differs before that tick.
    let replayed = scratch.path("beta.mcap");
    let id = unique_run_id("replay-beta");
    let out = replay(
        &id,
        &[
            r,
            "--set",
            "controller.beta=2.5",
            "--out",
            replayed.to_str().unwrap(),
        ],
    );
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let o = stdout(&out);
    let head = o
        .lines()
        .find(|l| l.contains("DIVERGENT at tick"))
        .unwrap_or_else(|| panic!("{o}"));
    let word_after = |w: &str| {
        let rest = &head[head.find(w).unwrap_or_else(|| panic!("{w} in {head}")) + w.len()..];
        rest.split([' ', ',', ')']).next().unwrap().to_string()
    };
    let tick: u64 = word_after("tick ").parse().unwrap();
    let uav: usize = word_after("UAV ").parse().unwrap();
    let field = word_after("field ");
    assert!(
        head.contains("setpoint (seq"),
        "a gain changes a setpoint first: {head}"
    );
    let (a, b) = (trace(&record), trace(&replayed));
    let find = |sps: &[(usize, SetpointMsg)]| {
        (sps.iter().find(|(u, sp)| *u == uav && sp.tick == tick))
            .map(|(_, sp)| sp.clone())
            .unwrap()
    };
    let (x, y) = (find(&a.1), find(&b.1));
    let value = |sp: &SetpointMsg| match field.as_str() {
        "cmd[0]" => format!("{:?}", sp.cmd[0]),
        "cmd[1]" => format!("{:?}", sp.cmd[1]),
        "iterations" => sp.iterations.to_string(),
        "status" => sp.status.to_string(),
        "phi_di" => format!("{:?}", sp.phi_di),
        "v1" => format!("{:?}", sp.v1),
        "v2" => format!("{:?}", sp.v2),
        other => panic!("a gain should first change the command or the solve, not {other}"),
    };
    assert_eq!(line_value(&o, "recorded"), value(&x), "{o}");
    assert_eq!(line_value(&o, "replayed"), value(&y), "{o}");
    assert_ne!(value(&x), value(&y));
    assert!(
        o.contains(&format!("recorded setpoint of UAV {uav} at tick {tick}")),
        "{o}"
    );
    assert!(o.contains("input r, phi, gap lead, gap lag = ["), "{o}");
    assert!(
        o.contains(&format!("replayed state of UAV {uav} at tick {tick}: x ")),
        "{o}"
    );
    // (A setpoint a loaded recorder missed is in one record only: compare the others.)
    let before = |sps: &[(usize, SetpointMsg)]| -> BTreeMap<(usize, u64, u64), [u64; 2]> {
        (sps.iter().filter(|(_, sp)| sp.tick < tick))
            .map(|(u, sp)| ((*u, sp.tick, sp.seq), sp.cmd.map(f64::to_bits)))
            .collect()
    };
    let (ba, bb) = (before(&a.1), before(&b.1));
    assert!(ba.len() + 3 >= (tick as usize) * 3 && bb.len() + 3 >= (tick as usize) * 3);
    for (k, cmd) in &ba {
        assert!(bb.get(k).is_none_or(|c| c == cmd), "setpoint {k:?}");
    }
    for (sa, sb) in a.0.iter().zip(&b.0).take_while(|(s, _)| s[0].tick <= tick) {
        let bits = |s: &[StateMsg]| {
            s.iter()
                .map(|u| [u.x.to_bits(), u.vy.to_bits()])
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(sa), bits(sb), "tick {}", sa[0].tick);
    }

    // A record cut short is refused, naming the file.
    let bytes = std::fs::read(&record).unwrap();
    let cut = scratch.path("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let out = replay(&unique_run_id("replay-cut"), &[cut.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cut.mcap: not a whole record"), "{err}");
}

#[test]
fn a_file_that_is_not_a_record_is_refused_with_its_name() {
    let _guard = lock();
    let scratch = Scratch::new("replay-bad");
    let garbage = scratch.path("garbage.mcap");
    std::fs::write(&garbage, b"this is not an MCAP file").unwrap();
    let out = replay(&unique_run_id("replay-bad"), &[garbage.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("garbage.mcap: not a whole record"), "{err}");
    let missing = scratch.path("missing.mcap");
    let out = replay(&unique_run_id("replay-bad"), &[missing.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("missing.mcap"),
        "{}",
        text(&out)
    );
    let out = replay(
        &unique_run_id("replay-bad"),
        &[garbage.to_str().unwrap(), "--tolerance=-1"],
    );
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--tolerance -1.0"),
        "{}",
        text(&out)
    );
}

#[test]
fn a_realtime_record_fed_again_open_loop_gives_its_setpoints() {
    let _guard = lock();
    let scratch = Scratch::new("replay-rt");
    let record = scratch.path("rt.mcap");
    let r = record.to_str().unwrap();
    let args = [
        "run",
        "--mode",
        "realtime",
        "--duration",
        "8",
        "--quiet",
        "--record",
        r,
    ];
    let out = run_encircle(&unique_run_id("replay-rt"), &args, LIMIT);
    assert!(out.status.success(), "{}", text(&out));
    let out = replay(&unique_run_id("replay-rt-same"), &[r]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let o = stdout(&out);
    let compared: usize = (o.split("identical (").nth(1))
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{}", text(&out)));
    // 800 ticks, three UAVs: nearly every tick answered.
    assert!(compared > 2000, "{o}");
    let out = replay(
        &unique_run_id("replay-rt-beta"),
        &[r, "--set", "controller.beta=2.5"],
    );
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let o = stdout(&out);
    assert!(
        o.contains("(realtime, open loop): DIVERGENT at tick "),
        "{o}"
    );
    assert!(o.contains(", setpoint (seq "), "{o}");
    // The NMPC reads what the record lacks: refused, saying so.
    let nmpc = scratch.path("nmpc.mcap");
    let scenario = encircle_tests::workspace().join("scenarios/paper-nmpc.toml");
    let n = nmpc.to_str().unwrap();
    let args = [
        "run",
        scenario.to_str().unwrap(),
        "--mode",
        "realtime",
        "--duration",
        "2",
        "--quiet",
        "--record",
        n,
    ];
    let out = run_encircle(&unique_run_id("replay-rt-nmpc"), &args, LIMIT);
    assert!(out.status.success(), "{}", text(&out));
    let out = replay(&unique_run_id("replay-rt-nmpc-r"), &[n]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("heading and speed"),
        "{}",
        text(&out)
    );
}
