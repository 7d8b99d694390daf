//! `encircle-bench monitor --foxglove`: what the live view in Foxglove costs. Realtime runs of
//! the paper case, recorded, alternate three ways: no live view, `--foxglove` with no client, and
//! `--foxglove` with a client subscribed to every channel (a Foxglove WebSocket client here, on
//! tungstenite, which the SDK's server already builds). Compared by the response time the plant
//! measures and by the monitor's CPU time (utime + stime from /proc, last seen before it ended).

use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tungstenite::client::IntoClientRequest;
use tungstenite::Message;

use crate::encircle::{binary_and_scratch, median};

#[derive(Clone, Copy, PartialEq)]
enum Variant {
    Off,
    NoClient,
    Client,
}

impl Variant {
    const ALL: [Variant; 3] = [Variant::Off, Variant::NoClient, Variant::Client];

    fn name(self) -> &'static str {
        match self {
            Variant::Off => "no live view",
            Variant::NoClient => "--foxglove",
            Variant::Client => "--foxglove+client",
        }
    }
}

/// One run's figures: response p50 and p99 (µs), the monitor's CPU (s), messages the client got.
struct Figures {
    p50: f64,
    p99: f64,
    cpu_s: f64,
    received: u64,
}

pub fn main(seconds: f64, rounds: usize) -> ExitCode {
    let (exe, dir) = match binary_and_scratch("fox") {
        Ok(v) => v,
        Err(code) => return code,
    };
    println!("live view overhead: paper case, realtime, {seconds} s per run, {rounds} rounds");
    println!(
        "{:<18} {:>5} {:>9} {:>9} {:>10} {:>9}",
        "run", "round", "p50 µs", "p99 µs", "monitor s", "received"
    );
    let mut all: Vec<Vec<Figures>> = Variant::ALL.iter().map(|_| Vec::new()).collect();
    for round in 0..rounds {
        for (k, v) in Variant::ALL.into_iter().enumerate() {
            let Some(f) = run_once(&exe, &dir, seconds, round, v) else {
                eprintln!("error: run {round} ({}) failed", v.name());
                return ExitCode::FAILURE;
            };
            let (name, p50, p99, cpu, n) = (v.name(), f.p50, f.p99, f.cpu_s, f.received);
            println!("{name:<18} {round:>5} {p50:>9.1} {p99:>9.1} {cpu:>10.3} {n:>9}");
            all[k].push(f);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    for (v, figs) in Variant::ALL.iter().zip(&mut all) {
        let m = |f: fn(&Figures) -> f64| median(&mut figs.iter().map(f).collect::<Vec<_>>());
        println!(
            "median {:<18} response p50 {:.1} µs, p99 {:.1} µs; monitor CPU {:.3} s",
            v.name(),
            m(|f| f.p50),
            m(|f| f.p99),
            m(|f| f.cpu_s)
        );
    }
    ExitCode::SUCCESS
}

fn free_port() -> Option<u16> {
    Some(
        TcpListener::bind("127.0.0.1:0")
            .ok()?
            .local_addr()
            .ok()?
            .port(),
    )
}

/// One realtime run recorded into `dir`, with the live view as `v` says.
fn run_once(exe: &Path, dir: &Path, seconds: f64, round: usize, v: Variant) -> Option<Figures> {
    let tag = format!("{round}-{}", v as u8);
    let record = dir.join(format!("r{tag}.mcap"));
    let port = free_port()?;
    let mut cmd = Command::new(exe);
    cmd.args([
        "run",
        "--mode",
        "realtime",
        "--duration",
        &seconds.to_string(),
    ])
    .arg("--record")
    .arg(&record)
    .args([
        "--run-id",
        &format!("bench-fox-{}-{tag}", std::process::id()),
    ]);
    if v != Variant::Off {
        cmd.arg(format!("--foxglove=127.0.0.1:{port}"));
    }
    let mut child = cmd
        .stdout(Stdio::null())
        .env("RUST_LOG", "warn")
        .spawn()
        .ok()?;
    let done = Arc::new(AtomicBool::new(false));
    let cpu = std::thread::spawn({
        let (record, done) = (record.clone(), done.clone());
        move || monitor_cpu(&record, &done)
    });
    let client = (v == Variant::Client).then(|| {
        let done = done.clone();
        std::thread::spawn(move || watch(port, &done))
    });
    let ok = child.wait().is_ok_and(|s| s.success());
    done.store(true, Ordering::Relaxed);
    let cpu_s = cpu.join().ok()?;
    let received = client.map_or(0, |c| c.join().unwrap_or(0));
    let report: serde_json::Value = std::fs::read(record.with_extension("plant.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok())
        .filter(|_| ok)?;
    let us = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN) / 1e3;
    Some(Figures {
        p50: us(&report["response"]["p50_ns"]),
        p99: us(&report["response"]["p99_ns"]),
        cpu_s,
        received,
    })
}

/// The pid of the monitor writing `record` (its command line names the record), if running.
fn monitor_pid(record: &Path) -> Option<u32> {
    let want = record.as_os_str().as_encoded_bytes();
    std::fs::read_dir("/proc").ok()?.flatten().find_map(|e| {
        let pid: u32 = e.file_name().to_str()?.parse().ok()?;
        let cmd = std::fs::read(e.path().join("cmdline")).ok()?;
        let mut args = cmd.split(|&b| b == 0);
        let is_monitor = args.clone().nth(1) == Some(b"monitor".as_slice());
        (is_monitor && args.any(|a| a == want)).then_some(pid)
    })
}

/// utime + stime of `pid`, s.
fn cpu_of(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(PathBuf::from(format!("/proc/{pid}/stat"))).ok()?;
    // Fields after the command name, which is in parentheses and may hold spaces.
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split(' ').collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf(3) reads a constant of the system.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Some(ticks / hz)
}

/// The monitor's CPU time, last seen before it ended (polled every 50 ms).
fn monitor_cpu(record: &Path, done: &AtomicBool) -> f64 {
    let mut pid = None;
    let mut last = f64::NAN;
    while !done.load(Ordering::Relaxed) {
        pid = pid.or_else(|| monitor_pid(record));
        if let Some(c) = pid.and_then(cpu_of) {
            last = c;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    last
}

/// A Foxglove client on `port`: subscribes to every channel advertised and counts the messages
/// until the server closes or the run is done.
fn watch(port: u16, done: &AtomicBool) -> u64 {
    let Some(mut ws) = connect(port, done) else {
        return 0;
    };
    let mut received = 0;
    while let Ok(m) = ws.read() {
        match m {
            Message::Text(t) => subscribe_all(&mut ws, t.as_str()),
            Message::Binary(b) if b.first() == Some(&1) => received += 1,
            Message::Close(_) => break,
            _ => {}
        }
    }
    received
}

type Ws = tungstenite::WebSocket<tungstenite::stream::MaybeTlsStream<std::net::TcpStream>>;

fn connect(port: u16, done: &AtomicBool) -> Option<Ws> {
    let deadline = Instant::now() + Duration::from_secs(20);
    while !done.load(Ordering::Relaxed) && Instant::now() < deadline {
        let mut req = format!("ws://127.0.0.1:{port}")
            .into_client_request()
            .ok()?;
        let proto = "foxglove.sdk.v1".parse().ok()?;
        req.headers_mut().insert("Sec-WebSocket-Protocol", proto);
        if let Ok((ws, _)) = tungstenite::connect(req) {
            return Some(ws);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    None
}

/// On an `advertise`, subscribes to each of its channels.
fn subscribe_all(ws: &mut Ws, text: &str) {
    let Ok(msg) = serde_json::from_str::<serde_json::Value>(text) else {
        return;
    };
    let Some(channels) = msg["channels"]
        .as_array()
        .filter(|_| msg["op"] == "advertise")
    else {
        return;
    };
    let subs: Vec<_> = channels
        .iter()
        .map(|c| serde_json::json!({"id": c["id"], "channelId": c["id"]}))
        .collect();
    let sub = serde_json::json!({"op": "subscribe", "subscriptions": subs});
    let _ = ws.send(Message::Text(sub.to_string().into()));
}
