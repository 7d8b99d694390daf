//! `encircle-tunnel probe`: a stranger on the network, for the tests of the link's TLS. It opens
//! a plain Zenoh peer that connects to an endpoint, with whatever identity it is given (none, a
//! certificate of another CA, or none at all over plain TCP), subscribes to every key, and says
//! after a while how many peers it reached and how many samples it heard: a run that only lets
//! its own peers in gives it none of either.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use zenoh::Wait;

/// What the probe saw.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct ProbeReport {
    pub peers: usize,
    pub samples: u64,
}

/// The probe's identity over TLS: the CA it trusts (to reach the server at all) and, if any,
/// the certificate it shows.
#[derive(Debug, Clone, Default)]
pub struct Identity {
    pub ca: Option<PathBuf>,
    pub cert: Option<PathBuf>,
    pub key: Option<PathBuf>,
}

/// Connects to `endpoint` as `who`, listens to every key for `seconds`, and reports.
pub fn probe(endpoint: &str, who: &Identity, seconds: f64) -> Result<ProbeReport, String> {
    let q = |p: &Option<PathBuf>| p.as_ref().map(|p| format!("{:?}", p.to_string_lossy()));
    let mut tls = String::new();
    for (k, v) in [
        ("root_ca_certificate", q(&who.ca)),
        ("connect_certificate", q(&who.cert)),
        ("connect_private_key", q(&who.key)),
    ] {
        if let Some(v) = v {
            tls += &format!("{k}: {v}, ");
        }
    }
    let json = format!(
        r#"{{ mode: "peer", connect: {{ endpoints: [{endpoint:?}], timeout_ms: 0,
             exit_on_failure: false,
             retry: {{ period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2 }} }},
           scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }},
           transport: {{ link: {{ tls: {{ {tls} verify_name_on_connect: false }} }} }} }}"#
    );
    let config = zenoh::Config::from_json5(&json).map_err(|e| format!("probe config: {e}"))?;
    let session = zenoh::open(config)
        .wait()
        .map_err(|e| format!("cannot open the probe's session: {e}"))?;
    let heard = Arc::new(AtomicU64::new(0));
    let count = heard.clone();
    let _all = session
        .declare_subscriber("**")
        .callback(move |_| {
            count.fetch_add(1, Ordering::Relaxed);
        })
        .wait()
        .map_err(|e| format!("cannot subscribe: {e}"))?;
    let mut peers = 0;
    let until = std::time::Instant::now() + Duration::from_secs_f64(seconds);
    while std::time::Instant::now() < until {
        std::thread::sleep(Duration::from_millis(100));
        peers = peers.max(session.info().peers_zid().wait().count());
    }
    Ok(ProbeReport {
        peers,
        samples: heard.load(Ordering::Relaxed),
    })
}
