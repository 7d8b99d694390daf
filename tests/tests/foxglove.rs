//! `--foxglove ADDR`: a live run watched over the Foxglove WebSocket protocol by a real client
//! (tests/python/foxglove_client.py, on the PyPI package `websockets`), and an address already
//! in use, which leaves the run going without the live view.
//!
//! The interpreter is that of `encircle_tests::python_interpreter`. Without `websockets` the
//! client test fails, naming the command that installs it.

use std::net::TcpListener;
use std::process::Command;
use std::sync::Mutex;
use std::time::Duration;

use encircle_tests::{run_encircle, start_run, text, unique_run_id, workspace, Scratch, TestRun};
use serde_json::Value;

/// The runs here load the machine's two cores: one at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn lock() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// The paper case's radius and swarm size (the built-in scenario).
const R_D: f64 = 1.5;
const N: usize = 3;

/// The Python interpreter with `websockets` (the test fails without it).
fn python() -> String {
    encircle_tests::python_with("websockets", "websockets", "the live view in Foxglove")
}

/// A port no one listens on now (the kernel's pick).
fn free_port() -> u16 {
    let l = TcpListener::bind("127.0.0.1:0").expect("bind an ephemeral port");
    l.local_addr().expect("its address").port()
}

/// The messages the client got on `topic`: (log time, body).
fn messages<'a>(seen: &'a Value, topic: &str) -> Vec<(u64, &'a Value)> {
    let Some(msgs) = seen["topics"][topic]["messages"].as_array() else {
        panic!("{topic} was not advertised: {}", seen["topics"]);
    };
    msgs.iter()
        .map(|m| (m["log_time"].as_u64().expect("a log time"), &m["body"]))
        .collect()
}

/// Log times that never go back, and span at least `span_s` of sim time.
fn assert_advancing(topic: &str, times: &[u64], span_s: f64) {
    assert!(
        times.windows(2).all(|w| w[0] <= w[1]),
        "{topic}: log times went back"
    );
    let span = (times.last().unwrap() - times[0]) as f64 * 1e-9;
    assert!(span >= span_s, "{topic}: log times span {span} s only");
}

/// Every channel of the record is served, with its schema; the scene is Foxglove's.
fn assert_channels(seen: &Value) {
    let topics = &seen["topics"];
    let mut want = vec![
        "/run",
        "/target",
        "/target/pose",
        "/plant/jitter",
        "/fault",
        "/summary",
    ];
    let per_uav: Vec<String> = (0..N)
        .flat_map(|i| {
            ["state", "setpoint"]
                .map(|c| format!("/uav/{i}/{c}"))
                .into_iter()
                .chain(["mpc", "inner"].map(|l| format!("/timing/{l}/{i}")))
        })
        .collect();
    want.extend(per_uav.iter().map(String::as_str));
    for t in want {
        assert_eq!(topics[t]["encoding"], "json", "{t}: {topics}");
    }
    assert_eq!(topics["/uav/0/state"]["schemaName"], "encircle.UavState");
    assert_eq!(
        topics["/swarm/poses"]["schemaName"],
        "foxglove.PosesInFrame"
    );
    assert_eq!(topics["/swarm/scene"]["schemaName"], "foxglove.SceneUpdate");
    assert_eq!(topics["/swarm/scene"]["encoding"], "protobuf");
}

/// Live states of UAV `i`: many, advancing, finite, moving, at a plausible distance.
fn assert_states(seen: &Value, i: usize) {
    let topic = format!("/uav/{i}/state");
    let msgs = messages(seen, &topic);
    assert!(msgs.len() >= 50, "{topic}: {} messages", msgs.len());
    let times: Vec<u64> = msgs.iter().map(|m| m.0).collect();
    assert_advancing(&topic, &times, 2.0);
    let pos = |b: &Value| (b["x"].as_f64(), b["y"].as_f64(), b["r"].as_f64());
    for (t, b) in &msgs {
        let (Some(_), Some(_), Some(r)) = pos(b) else {
            panic!("{topic} at {t}: not finite: {b}");
        };
        assert!(
            (0.3 * R_D..3.0 * R_D).contains(&r),
            "{topic}: r = {r} at {t}"
        );
        let lag = *t as f64 * 1e-9 - b["t"].as_f64().unwrap();
        assert!((0.0..0.1).contains(&lag), "{topic}: log time {t} vs {b}");
    }
    let (x0, y0, _) = pos(msgs[0].1);
    let (x1, y1, _) = pos(msgs.last().unwrap().1);
    let moved = (x1.unwrap() - x0.unwrap()).hypot(y1.unwrap() - y0.unwrap());
    assert!(moved > 0.05, "{topic}: moved {moved} m only");
}

/// The poses and the scene: every UAV, in `world`.
fn assert_poses(seen: &Value) {
    let poses = messages(seen, "/swarm/poses");
    assert!(poses.len() >= 20, "/swarm/poses: {} messages", poses.len());
    let times: Vec<u64> = poses.iter().map(|m| m.0).collect();
    assert_advancing("/swarm/poses", &times, 2.0);
    for (t, b) in &poses {
        assert_eq!(b["frame_id"], "world");
        let ps = b["poses"].as_array().expect("poses");
        assert_eq!(ps.len(), N, "/swarm/poses at {t}: {b}");
        for p in ps {
            let (x, y) = (&p["position"]["x"], &p["position"]["y"]);
            let r = x.as_f64().unwrap().hypot(y.as_f64().unwrap());
            assert!(r < 3.0 * R_D, "/swarm/poses at {t}: {p}");
        }
    }
    let scene = messages(seen, "/swarm/scene");
    assert!(scene.len() >= 10, "/swarm/scene: {} messages", scene.len());
    let last = scene.last().unwrap().1["entities"].as_array().unwrap();
    let mut ids: Vec<&str> = last.iter().map(|e| e[0].as_str().unwrap()).collect();
    ids.sort();
    assert_eq!(ids, ["target", "uav/0", "uav/1", "uav/2"]);
    assert!(last.iter().all(|e| e[1] == "world"), "{last:?}");
}

#[test]
fn a_foxglove_client_watches_every_uav_of_a_live_run() {
    let py = python();
    let _guard = lock();
    let addr = format!("127.0.0.1:{}", free_port());
    let flag = format!("--foxglove={addr}");
    let TestRun { id, run, .. } = start_run("foxglove", "realtime", "8", &["--quiet", &flag]);
    let client = workspace().join("tests/python/foxglove_client.py");
    let url = format!("ws://{addr}");
    // Bounded by the client itself: 20 s to connect, 40 s to listen.
    let seen = Command::new(&py)
        .arg(&client)
        .args([
            &url,
            &N.to_string(),
            "--connect-within",
            "20",
            "--listen",
            "40",
        ])
        .output()
        .expect("run foxglove_client.py");
    let out = run.finish(Duration::from_secs(60));
    assert!(out.status.success(), "{id}: {}", text(&out));
    assert!(seen.status.success(), "foxglove_client.py: {}", text(&seen));
    let seen: Value = serde_json::from_slice(&seen.stdout).expect("one JSON line");
    assert_eq!(seen["subprotocol"], "foxglove.sdk.v1");
    assert!(
        seen["closed"].as_bool().unwrap(),
        "the server closes at the run's end"
    );
    let caps = seen["server"]["capabilities"]
        .as_array()
        .expect("capabilities");
    assert!(caps.iter().any(|c| c == "time"), "{caps:?}");
    let times: Vec<u64> = seen["time"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_u64().unwrap())
        .collect();
    assert_advancing("time", &times, 2.0);
    assert_channels(&seen);
    let run_msgs = messages(&seen, "/run");
    assert_eq!(run_msgs.len(), 1, "/run once, on subscribing");
    assert_eq!(run_msgs[0].1["n"], N);
    for i in 0..N {
        assert_states(&seen, i);
    }
    assert_poses(&seen);
}

#[test]
fn an_address_in_use_leaves_the_run_going_without_the_live_view() {
    let _guard = lock();
    let taken = TcpListener::bind("127.0.0.1:0").expect("bind an ephemeral port");
    let addr = taken.local_addr().unwrap().to_string();
    let scratch = Scratch::new("foxglove-taken");
    let record = scratch.path("run.mcap");
    let id = unique_run_id("foxglove-taken");
    let args = [
        "run",
        "--mode",
        "realtime",
        "--duration",
        "2",
        "--quiet",
        &format!("--foxglove={addr}"),
        "--record",
        record.to_str().unwrap(),
    ];
    let out = run_encircle(&id, &args, Duration::from_secs(60));
    drop(taken);
    assert!(out.status.success(), "{id}: {}", text(&out));
    let stderr = String::from_utf8_lossy(&out.stderr);
    let said = format!("warning: monitor: --foxglove {addr}: ");
    assert_eq!(stderr.matches(&said).count(), 1, "said once: {stderr}");
    let line = stderr.lines().find(|l| l.contains(&said)).unwrap();
    assert!(line.contains("in use"), "{line}");
    assert!(line.ends_with("going on without the live view"), "{line}");
    assert!(record.exists(), "the record is written all the same");
}
