//! Runs over a Zenoh link (docs/ARCHITECTURE.md §8), through real processes: several iceoryx2
//! domains on this machine (one per host), each with its own prefix and root, bridged by one
//! `encircle-tunnel` per host over loopback TCP (or a veth pair into a network namespace), on a
//! port no other test uses. Realtime runs share the two cores, so the tests here take one lock;
//! none asserts a run time.

use std::path::{Path, PathBuf};
use std::process::Output;
use std::sync::Mutex;
use std::time::Duration;

use encircle_runtime::service::Domain;
use encircle_tests::{
    convergence, faults_of, gaps_settle, json_summary, processes_with, read_messages, read_record,
    run_against, setpoints_of, shm_files, text, unique_run_id, window_errors, Launched, Scratch,
    Summary,
};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());
const FAILSAFE: u64 = 2;
const HZ: usize = 100;

/// A loopback TCP port that was free a moment ago.
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// Runs `scenario` over a link on a fresh port; returns the output and the record's path.
fn fly(scratch: &Scratch, id: &str, scenario: &str, extra: &[&str]) -> std::process::Output {
    let record = scratch.path("link.mcap");
    let scenario = encircle_tests::workspace().join("scenarios").join(scenario);
    let listen = format!("deploy.listen=\"tcp/127.0.0.1:{}\"", free_port());
    let mut args = vec![
        "run",
        scenario.to_str().unwrap(),
        "--record",
        record.to_str().unwrap(),
        "--set",
        &listen,
        "--json",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    let out = Launched::start(id, &args).finish(Duration::from_secs(240));
    // Every process of both sides has ended, and both domains' files are gone.
    let left = processes_with(&format!("--domain {id}"));
    assert!(left.is_empty(), "processes left: {left:?}");
    assert_eq!(shm_files(id), 0, "near side's shared memory");
    assert_eq!(
        shm_files(&Domain::far_key(id)),
        0,
        "far side's shared memory"
    );
    out
}

fn summary(out: &std::process::Output) -> Summary {
    json_summary(out)
}

#[test]
fn the_paper_case_converges_with_its_three_agents_across_the_link() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let scratch = Scratch::new("link");
    let id = unique_run_id("link");
    let out = fly(&scratch, &id, "link-paper.toml", &[]);
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("every host is up across the link"), "{log}");
    let s = summary(&out);
    assert!(s.complete, "{s:?}");

    let data = read_record(&scratch.path("link.mcap"));
    assert_eq!(data.states.len(), 3);
    for (i, sp) in data.setpoints.iter().enumerate() {
        // Every setpoint of the far agents crossed the link to reach the record.
        assert!(sp.len() > 3000, "UAV {i}: {} setpoints", sp.len());
    }
    // As in the single-host test: radius within 15 s, angular speed within 10 s, gaps within
    // 20 s; the final errors are a realtime run's (some inner-loop setpoints arrive a tick late).
    let c = convergence(&data, 1.5, 0.15);
    eprintln!("{c:?}");
    c.assert_paper_case(1e-2, 2e-2);

    // Each setpoint in the record carries its round trip and the transport's share of it.
    let (msgs, _) = read_messages(&scratch.path("link.mcap"));
    let timed: Vec<(u64, u64)> = setpoints_of(&msgs, 1)
        .filter(|v| v.kind != "skip")
        .filter_map(|v| Some((v.round_trip_ns?, v.transport_ns?)))
        .collect();
    assert!(timed.len() > 3000, "{} timed setpoints", timed.len());
    assert!(timed.iter().all(|(rt, tr)| tr <= rt));
    // Timed across the link on the plant host's clock: every agent is far, with round trips
    // and a transport share; the MPC loop (100 ms) kept its deadlines.
    for (i, a) in s.timing.agents.iter().enumerate() {
        assert!(a.far, "{a:?}");
        let (rt, tr) = (&a.round_trip, &a.transport);
        assert!(rt.count > 3000, "{a:?}");
        assert!(tr.p50_ns <= rt.p50_ns);
        eprintln!(
            "agent {i} (far): round trip p50 {} p99 {} ns, transport p50 {} p99 {} ns; misses: mpc {} inner {} of {}",
            rt.p50_ns, rt.p99_ns, tr.p50_ns, tr.p99_ns,
            a.mpc.misses, a.inner.misses, a.inner.releases
        );
        let own = a.mpc.misses - a.mpc.plant_late;
        assert_eq!(own, 0, "agent {i}: {a:?}");
    }
}

#[test]
fn a_1_s_link_cut_sends_the_far_uavs_to_failsafe_and_the_formation_recovers() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let scratch = Scratch::new("cut");
    let id = unique_run_id("cut");
    let out = fly(&scratch, &id, "link-cut.toml", &[]);
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    let s = summary(&out);
    let data = read_record(&scratch.path("link.mcap"));
    let (msgs, _) = read_messages(&scratch.path("link.mcap"));

    // The record is whole across the cut: it is on the plant's side.
    for (i, st) in data.states.iter().enumerate() {
        assert_eq!(st.len(), 45 * HZ + 1, "UAV {i}");
    }
    // UAVs 1 and 2 (far) go to failsafe during the cut and leave it after; UAV 0 (near) never.
    let cut = 20 * HZ as u64;
    for uav in [1usize, 2] {
        let st = &data.states[uav];
        let entered = st
            .iter()
            .find(|r| r.tick > cut && r.flags & FAILSAFE != 0)
            .unwrap_or_else(|| panic!("UAV {uav} never went to failsafe"))
            .tick;
        let left = st
            .iter()
            .find(|r| r.tick > entered && r.flags & FAILSAFE == 0)
            .unwrap_or_else(|| panic!("UAV {uav} never left failsafe"))
            .tick;
        eprintln!(
            "UAV {uav}: failsafe from {:.2} s to {:.2} s",
            entered as f64 / HZ as f64,
            left as f64 / HZ as f64
        );
        assert!(
            entered <= cut + 30,
            "failsafe {} ticks into the cut",
            entered - cut
        );
        assert!(
            left >= cut + 100,
            "left failsafe before the link was back: {left}"
        );
        assert!(
            left <= cut + 300,
            "left failsafe {} ticks after the cut",
            left - cut
        );
    }
    assert!(
        data.states[0].iter().all(|r| r.flags & FAILSAFE == 0),
        "the near UAV flies on"
    );
    // The formation recovers: the gaps settle back to 2π/3 after the cut, and the end is tight.
    let end = data.states[0].len();
    let settled = gaps_settle(&data, &[0, 1, 2], cut as usize + 100, end, 0.05)
        .expect("the gaps settle after the cut");
    eprintln!(
        "gaps within 0.05 rad of 2π/3 from {:.2} s",
        settled as f64 / HZ as f64
    );
    let (er, ew, eg) = window_errors(&data, &[0, 1, 2], end - 3 * HZ..end, 1.5, 0.15);
    eprintln!("end: |r−R_D| {er:.2e}, |φ̇−φ_D| {ew:.2e}, gap {eg:.2e}");
    assert!(er < 0.05 && ew < 0.02 && eg < 0.05, "{er} {ew} {eg}");

    // The cut and what it caused are in the record.
    let events: Vec<String> = faults_of(&msgs).map(|e| e.kind.to_string()).collect();
    for kind in [
        "link_cut",
        "link_down",
        "link_up",
        "side_ready",
        "failsafe_entered",
        "failsafe_left",
    ] {
        assert!(
            events.iter().any(|e| e == kind),
            "{kind} in /fault: {events:?}"
        );
    }
    let faults = &s.faults;
    assert!(
        faults.iter().any(|f| f.kind == "link_cut"),
        "the cut in the summary: {faults:?}"
    );

    // One run, both sides of the comparison: the near agent's transport is shared memory, the far
    // ones' the link.
    for a in &s.timing.agents {
        eprintln!(
            "agent {} ({}): round trip p50 {} p99 {} ns, transport p50 {} p99 {} ns",
            a.uav,
            if a.far { "far" } else { "near" },
            a.round_trip.p50_ns,
            a.round_trip.p99_ns,
            a.transport.p50_ns,
            a.transport.p99_ns
        );
    }
    assert!(!s.timing.agents[0].far);
    assert!(s.timing.agents[1].far);

    // The scenario's rule (the formation back within 20 s of the link's return) held, live and
    // from the record. A rule the run breaks — a removal within 5 s of the link's return, where
    // the 1 s cut is shorter than the removal timeout — fails the report (exit 4) and is named.
    // (A formation rule of 0.5 s no longer breaks: the survivors' places hold the vehicles in
    // failsafe, so the ring keeps its spacing through the cut, docs/ARCHITECTURE.md §5.2.)
    let rule = s
        .expectations
        .iter()
        .find(|r| r.name == "re-forms-after-cut");
    assert_eq!(
        rule.map(|r| r.status.as_str()),
        Some("held"),
        "{:?}",
        s.expectations
    );
    let tight = scratch.path("tight.toml");
    std::fs::write(
        &tight,
        "[[expect]]\nname = \"a-removal\"\nafter = \"link_cut\"\nedge = \"end\"\n\
         expect = \"removed\"\nwithin = 5.0\n",
    )
    .unwrap();
    let record = scratch.path("link.mcap");
    let args = [
        "report",
        record.to_str().unwrap(),
        "--no-plots",
        "--check",
        "--expect",
        tight.to_str().unwrap(),
    ];
    let rep = run_against(&unique_run_id("cutrep"), &args, Duration::from_secs(120));
    let shown = text(&rep);
    assert_eq!(rep.status.code(), Some(4), "{shown}");
    assert!(shown.contains("held      re-forms-after-cut"), "{shown}");
    let named = "expect a-removal: after link_cut of all UAVs ended at t=21.00 s: removed not \
                 seen within 5.00 s (not seen by the end, t=45.00 s)";
    assert!(shown.contains(named), "{shown}");
}

#[test]
fn a_far_side_that_never_comes_up_is_a_clear_error() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let scratch = Scratch::new("nofar");
    let id = unique_run_id("nofar");
    // The far side is not started here, and nobody else will: the near side gives up.
    let out = fly(
        &scratch,
        &id,
        "link-paper.toml",
        &[
            "--set",
            "deploy.start_far=false",
            "--set",
            "deploy.connect_timeout=2",
        ],
    );
    let log = text(&out);
    assert!(!out.status.success(), "{log}");
    assert!(
        log.contains("host far did not come up across the link within 2 s"),
        "{log}"
    );
}

/// A network namespace of its own, joined to the host's by a veth pair, for one test; removed
/// (with the pair) on drop.
struct Netns {
    name: String,
    host_if: String,
    host_ip: String,
}

impl Netns {
    fn new() -> Self {
        let pid = std::process::id();
        let name = format!("enc-{pid}");
        let (host_if, ns_if) = (
            format!("ve{}a", pid % 100_000),
            format!("ve{}b", pid % 100_000),
        );
        let (a, b) = (pid % 250, (pid / 250) % 250);
        let host_ip = format!("10.{}.{a}.1", 200 + b % 50);
        let ns_ip = format!("10.{}.{a}.2", 200 + b % 50);
        let ip = |args: &str| {
            let out = std::process::Command::new("ip")
                .args(args.split_whitespace())
                .output()
                .unwrap_or_else(|e| panic!("ip {args}: {e}"));
            assert!(
                out.status.success(),
                "ip {args}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        };
        let _ = std::process::Command::new("ip")
            .args(["netns", "del", &name])
            .output();
        ip(&format!("netns add {name}"));
        let ns = Self {
            name: name.clone(),
            host_if: host_if.clone(),
            host_ip: host_ip.clone(),
        };
        ip(&format!("link add {host_if} type veth peer name {ns_if}"));
        ip(&format!("link set {ns_if} netns {name}"));
        ip(&format!("addr add {host_ip}/30 dev {host_if}"));
        ip(&format!("link set {host_if} up"));
        ip(&format!(
            "netns exec {name} ip addr add {ns_ip}/30 dev {ns_if}"
        ));
        ip(&format!("netns exec {name} ip link set {ns_if} up"));
        ip(&format!("netns exec {name} ip link set lo up"));
        ns
    }

    /// Takes the host's end of the pair down or up: a real cut of the link.
    fn set_link(&self, up: bool) {
        let state = if up { "up" } else { "down" };
        let out = std::process::Command::new("ip")
            .args(["link", "set", &self.host_if, state])
            .output()
            .expect("ip link set");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        // Deleting the namespace deletes its end of the pair, and with it the host's.
        let _ = std::process::Command::new("ip")
            .args(["netns", "del", &self.name])
            .output();
    }
}

#[test]
fn the_far_side_in_its_own_network_namespace_rides_out_a_real_1_s_cut_of_its_veth() {
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    // A test that did not run must not pass.
    assert!(
        root,
        "ip netns needs root: run this test as root (`sudo -E env PATH=$PATH cargo test --release \
         -p encircle-tests --test link`), as CI does"
    );
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let ns = Netns::new();
    let scratch = Scratch::new("netns");
    let id = unique_run_id("netns");
    let record = scratch.path("link.mcap");
    let scenario = encircle_tests::workspace().join("scenarios/link-paper.toml");
    let listen = format!("deploy.listen=\"tcp/{}:{}\"", ns.host_ip, free_port());
    let netns = format!("deploy.netns=\"{}\"", ns.name);
    let run = Launched::start(
        &id,
        &[
            "run",
            scenario.to_str().unwrap(),
            "--duration",
            "40",
            "--record",
            record.to_str().unwrap(),
            "--set",
            "deploy.far_agents=[1,2]",
            "--set",
            &listen,
            "--set",
            &netns,
            "--json",
            "--quiet",
        ],
    );
    // Far into the run (start-up takes a second or two), the veth goes down for 1 s.
    std::thread::sleep(Duration::from_secs(14));
    ns.set_link(false);
    std::thread::sleep(Duration::from_secs(1));
    ns.set_link(true);
    let out = run.finish(Duration::from_secs(120));
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    let left = processes_with(&format!("--domain {id}"));
    assert!(left.is_empty(), "processes left: {left:?}");
    assert_eq!(shm_files(&Domain::far_key(&id)), 0);
    let data = read_record(&record);
    // The far UAVs went to failsafe once, for about the cut, and came back; the near one never.
    for uav in [1usize, 2] {
        let st = &data.states[uav];
        let entered: Vec<u64> = st
            .windows(2)
            .filter(|w| w[0].flags & FAILSAFE == 0 && w[1].flags & FAILSAFE != 0)
            .map(|w| w[1].tick)
            .collect();
        assert_eq!(
            entered.len(),
            1,
            "UAV {uav}: failsafe entries at ticks {entered:?}"
        );
        let left = st
            .iter()
            .find(|r| r.tick > entered[0] && r.flags & FAILSAFE == 0)
            .expect("left failsafe")
            .tick;
        let took = (left - entered[0]) as f64 / HZ as f64;
        eprintln!(
            "UAV {uav}: failsafe at {:.2} s for {took:.2} s",
            entered[0] as f64 / HZ as f64
        );
        assert!(
            (0.5..5.0).contains(&took),
            "UAV {uav}: {took} s in failsafe"
        );
    }
    assert!(data.states[0].iter().all(|r| r.flags & FAILSAFE == 0));
    let end = data.states[0].len();
    let (er, ew, eg) = window_errors(&data, &[0, 1, 2], end - 3 * HZ..end, 1.5, 0.15);
    eprintln!("end: |r−R_D| {er:.2e}, |φ̇−φ_D| {ew:.2e}, gap {eg:.2e}");
    assert!(er < 0.05 && ew < 0.02 && eg < 0.05, "{er} {ew} {eg}");
}

/// The hosts of `scenarios/hosts-paper.toml` besides the plant's.
const VEHICLE_HOSTS: [&str; 3] = ["uav0", "uav1", "uav2"];

/// Runs the scenario file `scenario` over its hosts, all started here; checks that every
/// process of every host has ended and that no host's shared memory is left.
fn fly_hosts(scratch: &Scratch, id: &str, scenario: &Path, extra: &[&str]) -> Output {
    let record = scratch.path("hosts.mcap");
    let mut args = vec![
        "run",
        scenario.to_str().unwrap(),
        "--record",
        record.to_str().unwrap(),
        "--json",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    let out = Launched::start(id, &args).finish(Duration::from_secs(240));
    let left = processes_with(&format!("--domain {id}"));
    assert!(left.is_empty(), "processes left: {left:?}");
    assert_eq!(shm_files(id), 0, "the plant host's shared memory");
    for h in VEHICLE_HOSTS {
        assert_eq!(
            shm_files(&format!("{id}.{h}")),
            0,
            "host {h}'s shared memory"
        );
    }
    out
}

fn hosts_paper() -> PathBuf {
    encircle_tests::workspace().join("scenarios/hosts-paper.toml")
}

/// `scenarios/hosts-paper.toml` with `extra` TOML after it, as a file of the scratch directory.
fn hosts_paper_with(scratch: &Scratch, name: &str, extra: &str) -> PathBuf {
    let text = std::fs::read_to_string(hosts_paper()).unwrap() + extra;
    let path = scratch.path(name);
    std::fs::write(&path, text).unwrap();
    path
}

/// Ignored in the default run, and said so: on this project's 2-vCPU VM it passed 4 of 8 runs
/// (when it fails, 5–7 of 3000 inner deadlines of a far agent are missed against the 3 that
/// `--check` allows, on single Zenoh propagations that stall for 20–30 ms); issue 27 is open on
/// it. `cargo test --release -p encircle-tests --test link -- --ignored` runs it.
#[test]
#[ignore = "passes about half the runs on a 2-vCPU VM (Zenoh propagation stalls of 20-30 ms); run with --ignored"]
fn each_agent_on_a_host_of_its_own_converges_and_the_timing_contract_holds() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let scratch = Scratch::new("hosts");
    let id = unique_run_id("hosts");
    let out = fly_hosts(
        &scratch,
        &id,
        &hosts_paper(),
        &["--duration", "30", "--check"],
    );
    let log = text(&out);
    // `--check`: the deadline contract held (exit 4 otherwise).
    assert!(out.status.success(), "{log}");
    let s = summary(&out);
    assert!(s.complete, "{s:?}");
    let c = convergence(&read_record(&scratch.path("hosts.mcap")), 1.5, 0.15);
    eprintln!("{c:?}");
    c.assert_paper_case(1e-2, 2e-2);
    // Each host's figures: the plant's runs no agent; each vehicle's one, across the link.
    let names: Vec<&str> = s.hosts.iter().map(|h| h.name.as_str()).collect();
    assert_eq!(names, ["sim", "uav0", "uav1", "uav2"]);
    assert!(s.hosts[0].plant && s.hosts[0].uavs.is_empty());
    for (i, h) in s.hosts[1..].iter().enumerate() {
        assert_eq!(h.uavs, [i]);
        assert!(s.timing.agents[i].far);
        assert!(h.round_trip.count > 2500, "{h:?}");
        assert!(h.transport.p50_ns <= h.round_trip.p50_ns, "{h:?}");
        assert_eq!(h.mpc_misses, 0, "{h:?}");
        assert_eq!(h.failsafe_entries, 0, "{h:?}");
        eprintln!(
            "host {}: round trip p50 {} p99 {} ns, transport p50 {} ns; inner misses {} of {}",
            h.name,
            h.round_trip.p50_ns,
            h.round_trip.p99_ns,
            h.transport.p50_ns,
            h.inner_misses,
            h.inner_releases
        );
    }
    // Every host said it was ready, and the record has it.
    let (msgs, _) = read_messages(&scratch.path("hosts.mcap"));
    let ready = faults_of(&msgs).filter(|e| e.kind == "side_ready").count();
    assert_eq!(ready, 3, "one side_ready per vehicle host");
}

/// The CSV of `encircle report --format csv` of `record`.
fn csv_of(record: &Path) -> String {
    let args = [
        "report",
        record.to_str().unwrap(),
        "--format",
        "csv",
        "--no-plots",
    ];
    let out = run_against(&unique_run_id("csv"), &args, Duration::from_secs(120));
    assert!(out.status.success(), "{}", text(&out));
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn a_lockstep_run_over_hosts_is_the_one_host_run_byte_for_byte_and_replays_identical() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let scratch = Scratch::new("lockhosts");
    // Over four hosts: the plant waits for every agent's answer across the link.
    let id = unique_run_id("lockhosts");
    let lockstep = ["--mode", "lockstep", "--duration", "20"];
    let out = fly_hosts(&scratch, &id, &hosts_paper(), &lockstep);
    assert!(out.status.success(), "{}", text(&out));
    let hosts_csv = csv_of(&scratch.path("hosts.mcap"));
    // The same scenario on one host.
    let one = Scratch::new("lockone");
    let plain = std::fs::read_to_string(hosts_paper()).unwrap();
    let plain = plain.split("[[deploy.host]]").next().unwrap().to_string();
    let path = one.path("one-host.toml");
    std::fs::write(&path, plain).unwrap();
    let record = one.path("one.mcap");
    let mut args = vec![
        "run",
        path.to_str().unwrap(),
        "--record",
        record.to_str().unwrap(),
    ];
    args.extend_from_slice(&["--json", "--quiet"]);
    args.extend_from_slice(&lockstep);
    let out = Launched::start(&unique_run_id("lockone"), &args).finish(Duration::from_secs(240));
    assert!(out.status.success(), "{}", text(&out));
    let one_csv = csv_of(&record);
    assert_eq!(one_csv.lines().count(), 2002, "a header and 2001 ticks");
    assert!(
        hosts_csv == one_csv,
        "the CSVs differ: {}",
        first_difference(&hosts_csv, &one_csv)
    );
    // `encircle replay` of the run over hosts (on this one) says identical.
    let record = scratch.path("hosts.mcap");
    let args = ["replay", record.to_str().unwrap()];
    let out = run_against(&unique_run_id("lockrep"), &args, Duration::from_secs(240));
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains(": identical ("), "{log}");
    assert!(log.contains("the run spanned 4 hosts"), "{log}");
}

/// The first line where `a` and `b` differ, for a failure message.
fn first_difference(a: &str, b: &str) -> String {
    let pair = a
        .lines()
        .zip(b.lines())
        .enumerate()
        .find(|(_, (x, y))| x != y);
    match pair {
        Some((i, (x, y))) => format!("line {}: {x:?} against {y:?}", i + 1),
        None => format!("{} lines against {}", a.lines().count(), b.lines().count()),
    }
}

/// The plant host's endpoint as its launcher resolved it (`resolved`: the `.toml` beside the
/// record), once it has written it.
fn resolved_endpoint(resolved: &Path) -> String {
    let text = encircle_tests::wait_for_file(resolved);
    let s = encircle_runtime::scenario::ScenarioSource::from_str("resolved", &text)
        .unwrap()
        .load()
        .unwrap();
    s.deploy.listen_endpoint().to_string()
}

/// `encircle-tunnel probe ARGS`: what a stranger reached and heard.
fn probe(args: &[&str]) -> serde_json::Value {
    let exe = encircle_tests::encircle_bin().with_file_name("encircle-tunnel");
    let out = std::process::Command::new(&exe)
        .arg("probe")
        .args(args)
        .output()
        .expect("encircle-tunnel probe");
    assert!(out.status.success(), "{}", text(&out));
    serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{e}: {}", text(&out)))
}

#[test]
fn a_peer_without_the_runs_certificate_is_refused_recorded_and_the_run_flies_on() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let scratch = Scratch::new("tls");
    let id = unique_run_id("tls");
    let record = scratch.path("hosts.mcap");
    let scenario = hosts_paper();
    let run = Launched::start(
        &id,
        &[
            "run",
            scenario.to_str().unwrap(),
            "--duration",
            "25",
            "--set",
            "deploy.tls=\"on\"",
            "--record",
            record.to_str().unwrap(),
            "--json",
            "--quiet",
        ],
    );
    let ep = resolved_endpoint(&record.with_extension("toml"));
    let addr = ep.strip_prefix("tcp/").expect("a tcp endpoint");
    let ca = encircle_runtime::paths::RunDir::new(&id)
        .file("certs")
        .join("ca.pem");
    std::thread::sleep(Duration::from_secs(6));
    assert!(
        ca.is_file(),
        "the launcher made the run's CA: {}",
        ca.display()
    );
    let ca = ca.to_str().unwrap().to_string();
    let tls = format!("tls/{addr}");
    // Plain TCP, TLS without a certificate, and TLS with another CA's: none gets in.
    for args in [
        vec!["--connect", ep.as_str()],
        vec!["--connect", tls.as_str(), "--ca", ca.as_str()],
        vec!["--connect", tls.as_str(), "--ca", ca.as_str(), "--foreign"],
    ] {
        let seen = probe(&args);
        eprintln!("probe {args:?}: {seen}");
        assert_eq!(seen["peers"], 0, "{args:?} reached the run: {seen}");
        assert_eq!(seen["samples"], 0, "{args:?} heard the run: {seen}");
    }
    let out = run.finish(Duration::from_secs(120));
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(
        log.contains("refused a peer without a certificate of the run's CA"),
        "{log}"
    );
    let s = summary(&out);
    assert!(s.complete);
    // The refusals are in the record, and the swarm flew on: nobody went to failsafe.
    let (msgs, _) = read_messages(&record);
    let refused = faults_of(&msgs)
        .filter(|e| e.kind == "peer_refused")
        .count();
    assert!(refused >= 3, "{refused} refusals recorded");
    assert_eq!(s.failsafe_ticks, 0);
    let c = convergence(&read_record(&record), 1.5, 0.15);
    c.assert_paper_case(1e-2, 2e-2);
}

#[test]
fn a_hosts_link_cut_and_its_crash_send_only_its_uavs_to_failsafe_and_they_rejoin() {
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let scratch = Scratch::new("hostfault");
    let id = unique_run_id("hostfault");
    // UAV 2's host loses its link for 1 s at 10 s; UAV 1's crashes at 16 s and is started again
    // 2 s later.
    let faults = "\n[supervisor]\nrestart = true\nrestart_delay = 2.0\n\
        [[fault]]\nat = 10.0\nduration = 1.0\nuav = 2\nkind = \"link_cut\"\n\
        [[fault]]\nat = 16.0\nuav = 1\nkind = \"host_crash\"\n";
    let path = hosts_paper_with(&scratch, "faults.toml", faults);
    let out = fly_hosts(&scratch, &id, &path, &["--duration", "60"]);
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    let data = read_record(&scratch.path("hosts.mcap"));
    let episodes = |uav: usize| -> Vec<(u64, u64)> {
        let st = &data.states[uav];
        let mut out = Vec::new();
        let mut from = None;
        for r in st {
            match (from, r.flags & FAILSAFE != 0) {
                (None, true) => from = Some(r.tick),
                (Some(f), false) => {
                    out.push((f, r.tick));
                    from = None;
                }
                _ => {}
            }
        }
        out.extend(from.map(|f| (f, u64::MAX)));
        out
    };
    let (cut, crash) = (10 * HZ as u64, 16 * HZ as u64);
    // UAV 0 flies on throughout.
    assert!(episodes(0).is_empty(), "UAV 0: {:?}", episodes(0));
    // UAV 2: one failsafe, within the setpoint timeout of the cut, ended once its link is back.
    let e2 = episodes(2);
    assert_eq!(e2.len(), 1, "UAV 2: {e2:?}");
    assert!(e2[0].0 > cut && e2[0].0 <= cut + 30, "UAV 2: {e2:?}");
    assert!(
        e2[0].1 >= cut + 100 && e2[0].1 <= cut + 300,
        "UAV 2: {e2:?}"
    );
    // UAV 1: failsafe within the setpoint timeout of its host's crash, left when it is back.
    let e1 = episodes(1);
    assert_eq!(e1.len(), 1, "UAV 1: {e1:?}");
    assert!(e1[0].0 > crash && e1[0].0 <= crash + 30, "UAV 1: {e1:?}");
    assert!(e1[0].1 != u64::MAX, "UAV 1 never rejoined: {e1:?}");
    eprintln!(
        "UAV 1 in failsafe from tick {} to {}; UAV 2 from {} to {}",
        e1[0].0, e1[0].1, e2[0].0, e2[0].1
    );
    // While UAV 1 was down the others re-spaced to half a turn apart; at the end all three fly
    // the formation again.
    let (back, end) = (e1[0].1 as usize, data.states[0].len());
    let down = (crash as usize + 300)..(back.min(crash as usize + 450));
    if down.len() > 50 {
        let (_, _, eg) = window_errors(&data, &[0, 2], down.clone(), 1.5, 0.15);
        eprintln!("re-spaced gap error over ticks {down:?}: {eg:.3}");
    }
    let (er, ew, eg) = window_errors(&data, &[0, 1, 2], end - 3 * HZ..end, 1.5, 0.15);
    eprintln!("end: |r−R_D| {er:.2e}, |φ̇−φ_D| {ew:.2e}, gap {eg:.2e}");
    assert!(er < 0.05 && ew < 0.02 && eg < 0.1, "{er} {ew} {eg}");
    // The record and the summary say what happened, host by host.
    let (msgs, _) = read_messages(&scratch.path("hosts.mcap"));
    let events: Vec<(String, String)> = faults_of(&msgs)
        .map(|e| (e.kind.to_string(), e.uav.to_string()))
        .collect();
    for (kind, uav) in [
        ("link_cut", "2"),
        ("link_down", "2"),
        ("link_up", "2"),
        ("host_crash", "1"),
        ("process_exit", "1"),
        ("process_restart", "1"),
        ("removed", "1"),
        ("rejoined", "1"),
    ] {
        assert!(
            events.iter().any(|(k, u)| k == kind && u == uav),
            "{kind} of UAV {uav} in /fault: {events:?}"
        );
    }
    let s = summary(&out);
    let host = |name: &str| s.hosts.iter().find(|h| h.name == name).unwrap();
    let (h1, h2) = (host("uav1"), host("uav2"));
    assert_eq!((h1.failsafe_entries, h1.recoveries), (1, 1), "{h1:?}");
    assert_eq!((h2.failsafe_entries, h2.recoveries), (1, 1), "{h2:?}");
    assert!(h1.faults.iter().any(|f| f.kind == "host_crash"), "{h1:?}");
    assert!(h2.faults.iter().any(|f| f.kind == "link_cut"), "{h2:?}");
    assert_eq!(host("uav0").failsafe_entries, 0);
    // The plant's launcher planned the host's death: the run is clean.
    assert!(log.contains("host 2 (pid"), "{log}");
}

#[test]
fn a_hosts_link_rides_out_the_removal_of_its_shared_memory_files_under_it() {
    // What a sweep that took a live run's files for a dead one's did (fixed in the sweep): the
    // tunnel's bridges, open since the start, keep carrying; it never reopens them.
    let _guard = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let scratch = Scratch::new("swept");
    let id = unique_run_id("swept");
    let record = scratch.path("hosts.mcap");
    let scenario = hosts_paper();
    let run = Launched::start(
        &id,
        &[
            "run",
            scenario.to_str().unwrap(),
            "--duration",
            "16",
            "--record",
            record.to_str().unwrap(),
            "--json",
            "--quiet",
        ],
    );
    std::thread::sleep(Duration::from_secs(8));
    let prefix = Domain::prefix_for(&format!("{id}.uav1"));
    let mut removed = 0;
    for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        if e.file_name().to_string_lossy().starts_with(&prefix) {
            removed += usize::from(std::fs::remove_file(e.path()).is_ok());
        }
    }
    assert!(removed > 0, "host uav1 had files in /dev/shm");
    let out = run.finish(Duration::from_secs(120));
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(!log.contains("Failed to bridge"), "{log}");
    let data = read_record(&record);
    assert!(
        data.states[1].iter().all(|r| r.flags & FAILSAFE == 0),
        "UAV 1 kept its link"
    );
}
