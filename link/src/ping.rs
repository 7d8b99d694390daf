//! Zenoh's own round trip, for `encircle-bench link` to hold the tunnels against: a plain ping
//! and pong over two sessions opened with the tunnel's configuration ([`crate::config`]: the
//! plant host's end listening, another host's connecting, TLS or not), publishers and
//! subscribers declared as the Zenoh carrier declares its channels (reliable, remote peers
//! only), one ping of `size` bytes per `period`, as the plant's ticks are paced. The pong answers
//! from Zenoh's callback; the ping's thread waits for the answer, as a tunnel waits for a frame.
//! The pong runs in a process of its own (`encircle-tunnel pong`), as a far host's tunnel does.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use zenoh::qos::Reliability;
use zenoh::sample::Locality;
use zenoh::Wait;

use crate::config::{self, Role, TlsFiles};

/// The ping's figures, printed as one JSON line.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct PingReport {
    pub count: u64,
    pub lost: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
    pub mean_ns: f64,
}

/// How long the ping waits for one answer before it counts the ping lost.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(1);
/// How long the ping waits for the pong to connect.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(20);

fn keys(tag: &str) -> (String, String) {
    (
        format!("encircle-ping/{tag}/ping"),
        format!("encircle-ping/{tag}/pong"),
    )
}

/// Answers every ping on `endpoint` (a spoke that connects to it) until killed.
pub fn pong(endpoint: &str, tag: &str, tls: Option<&TlsFiles>) -> Result<(), String> {
    let role = Role::Spoke {
        connect: endpoint.into(),
    };
    let session = zenoh::open(config::config(&role, tls)?)
        .wait()
        .map_err(|e| format!("cannot open the Zenoh session: {e}"))?;
    let (ping_key, pong_key) = keys(tag);
    let publisher = session
        .declare_publisher(pong_key)
        .allowed_destination(Locality::Remote)
        .reliability(Reliability::Reliable)
        .wait()
        .map_err(|e| format!("cannot declare the pong publisher: {e}"))?;
    let _subscriber = session
        .declare_subscriber(ping_key)
        .allowed_origin(Locality::Remote)
        .callback(move |sample| {
            let _ = publisher
                .put(sample.payload().to_bytes().into_owned())
                .wait();
        })
        .wait()
        .map_err(|e| format!("cannot declare the ping subscriber: {e}"))?;
    loop {
        std::thread::sleep(Duration::from_secs(3600));
    }
}

/// Pings a pong started here (`exe pong …`) every `period` for `seconds`, with `size` bytes.
pub fn ping(
    exe: &std::path::Path,
    endpoint: &str,
    seconds: f64,
    period: Duration,
    size: usize,
    tls: Option<(&TlsFiles, &TlsFiles)>,
) -> Result<PingReport, String> {
    let tag = format!("p{}", std::process::id());
    let role = Role::Hub {
        listen: endpoint.into(),
    };
    let session = zenoh::open(config::config(&role, tls.map(|t| t.0))?)
        .wait()
        .map_err(|e| format!("cannot open the Zenoh session: {e}"))?;
    let (ping_key, pong_key) = keys(&tag);
    let publisher = session
        .declare_publisher(ping_key)
        .allowed_destination(Locality::Remote)
        .reliability(Reliability::Reliable)
        .wait()
        .map_err(|e| format!("cannot declare the ping publisher: {e}"))?;
    let answers = session
        .declare_subscriber(pong_key)
        .allowed_origin(Locality::Remote)
        .wait()
        .map_err(|e| format!("cannot declare the pong subscriber: {e}"))?;
    let mut cmd = Command::new(exe);
    cmd.args(["pong", "--endpoint", endpoint, "--tag", &tag]);
    if let Some((_, far)) = tls {
        cmd.arg("--ca").arg(&far.ca).arg("--cert").arg(&far.cert);
        cmd.arg("--key").arg(&far.key);
    }
    let mut child = cmd
        .stdin(Stdio::null())
        .spawn()
        .map_err(|e| format!("cannot start the pong: {e}"))?;
    let result = measure(&publisher, &answers, seconds, period, size);
    let _ = child.kill();
    let _ = child.wait();
    result
}

/// Waits for the pong, then times one ping per `period`.
fn measure(
    publisher: &zenoh::pubsub::Publisher<'_>,
    answers: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    seconds: f64,
    period: Duration,
    size: usize,
) -> Result<PingReport, String> {
    let mut payload = vec![0u8; size.max(8)];
    let connected = Instant::now();
    loop {
        let _ = publisher.put(payload.clone()).wait();
        if let Ok(Some(_)) = answers.recv_timeout(Duration::from_millis(50)) {
            break;
        }
        if connected.elapsed() > CONNECT_TIMEOUT {
            return Err(format!("no pong within {CONNECT_TIMEOUT:?}"));
        }
    }
    while let Ok(Some(_)) = answers.try_recv() {}
    let mut h = hdrhistogram::Histogram::<u64>::new_with_bounds(1_000, 10_000_000_000, 3)
        .expect("valid bounds");
    let (mut count, mut lost, mut sum) = (0u64, 0u64, 0f64);
    let start = Instant::now() + period;
    let total = (seconds / period.as_secs_f64()).round() as u64;
    for i in 0..total {
        let due = start + period * i as u32;
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        payload[..8].copy_from_slice(&i.to_le_bytes());
        let sent = Instant::now();
        let _ = publisher.put(payload.clone()).wait();
        match wait_for(answers, i) {
            Some(()) => {
                let rt = sent.elapsed().as_nanos() as u64;
                let _ = h.record(rt.max(1_000));
                sum += rt as f64;
                count += 1;
            }
            None => lost += 1,
        }
    }
    Ok(PingReport {
        count,
        lost,
        p50_ns: h.value_at_quantile(0.5),
        p99_ns: h.value_at_quantile(0.99),
        max_ns: h.max(),
        mean_ns: sum / count.max(1) as f64,
    })
}

/// Waits for the answer to ping `i` (older answers, of pings counted lost, are skipped).
fn wait_for(
    answers: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    i: u64,
) -> Option<()> {
    let until = Instant::now() + ANSWER_TIMEOUT;
    loop {
        let left = until.checked_duration_since(Instant::now())?;
        let sample = answers.recv_timeout(left).ok()??;
        let bytes = sample.payload().to_bytes();
        if bytes.len() >= 8 && u64::from_le_bytes(bytes[..8].try_into().ok()?) == i {
            return Some(());
        }
    }
}
