//! Runs over a Zenoh link (docs/ARCHITECTURE.md §8), through real processes: two iceoryx2 domains on this
//! machine, each with its own prefix and root, bridged by two `encircle-tunnel`s over loopback
//! TCP, on a port no other test uses. Realtime runs share the two cores, so the tests here take
//! one lock; none asserts a run time.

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
    assert!(log.contains("the far side is up across the link"), "{log}");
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
    // from the record; the same rule with 0.5 s is broken, and named with when it re-formed.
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
        "[[expect]]\nname = \"too-soon\"\nafter = \"link_cut\"\nedge = \"end\"\n\
         expect = \"formation\"\nwithin = 0.5\n",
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
    let named = "expect too-soon: after link_cut of all UAVs ended at t=21.00 s: formation not \
                 seen within 0.50 s (first at ";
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
        log.contains("the far side did not come up across the link within 2 s"),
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
