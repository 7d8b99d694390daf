//! The Zenoh session of a tunnel, as configuration: the one place that says how a host's end of
//! the link talks, so that the tunnel and the benchmark's plain Zenoh ping (`encircle-tunnel
//! ping`) open their sessions the same way.
//!
//! The topology is a star of peers (docs/ARCHITECTURE.md §8.2): the plant host's session
//! listens ([`Role::Hub`]), every other host's connects to it ([`Role::Spoke`]), retrying. In
//! peer-to-peer routing a peer forwards nothing between two others, so a host hears the plant's
//! side only. Scouting is off (no multicast, no gossip): a session talks to the peers it is
//! given, and to no one else on the network.

use std::path::{Path, PathBuf};

/// Which end of the star a session is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Role {
    /// The plant host's: listens on the endpoint.
    Hub { listen: String },
    /// Another host's: connects to the plant host's endpoint, retrying every 0.1–1 s.
    Spoke { connect: String },
}

/// The TLS files of one host: the run's CA, and the host's certificate and key, which it shows
/// both when it listens and when it connects (mutual authentication).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    pub ca: PathBuf,
    pub cert: PathBuf,
    pub key: PathBuf,
}

impl TlsFiles {
    /// The files of host `name` in the run's certificate directory `dir` (`encircle certs`).
    pub fn of_host(dir: &Path, name: &str) -> Self {
        Self {
            ca: dir.join(crate::certs::CA_CERT),
            cert: dir.join(format!("{name}.pem")),
            key: dir.join(format!("{name}.key")),
        }
    }

    /// The first file that is missing, if any.
    pub fn missing(&self) -> Option<&Path> {
        [&self.ca, &self.cert, &self.key]
            .into_iter()
            .find(|p| !p.is_file())
            .map(PathBuf::as_path)
    }
}

/// `ep` as the session uses it: over TLS, `tcp/` becomes `tls/`.
pub fn endpoint(ep: &str, tls: bool) -> String {
    match (tls, ep.strip_prefix("tcp/")) {
        (true, Some(addr)) => format!("tls/{addr}"),
        _ => ep.to_string(),
    }
}

/// The session's configuration, as JSON5 for [`zenoh::Config::from_json5`].
///
/// - Peer mode, scouting off, and a connecting peer that retries for ever (a host's launcher
///   gives up after `deploy.connect_timeout`, not its tunnel).
/// - TLS, when given: the host's certificate and key both to listen and to connect, the run's CA
///   as the only root, client certificates required (`enable_mtls`). Names are not verified
///   (`verify_name_on_connect = false`): the run's CA signs only the run's hosts, so a chain to
///   it is what proves a peer is one; a name check would add nothing but a tie to the address
///   (a lab's plant host listens on `0.0.0.0`, or behind NAT).
pub fn json5(role: &Role, tls: Option<&TlsFiles>) -> String {
    let quoted = |s: &str| serde_quote(s);
    let on = tls.is_some();
    let (listen, connect) = match role {
        Role::Hub { listen } => (quoted(&endpoint(listen, on)), String::new()),
        Role::Spoke { connect } => (String::new(), quoted(&endpoint(connect, on))),
    };
    let tls_block = tls.map_or(String::new(), |t| {
        let (ca, cert, key) = (
            quoted(&t.ca.to_string_lossy()),
            quoted(&t.cert.to_string_lossy()),
            quoted(&t.key.to_string_lossy()),
        );
        format!(
            r#"
  transport: {{
    link: {{
      tls: {{
        root_ca_certificate: {ca},
        listen_certificate: {cert},
        listen_private_key: {key},
        connect_certificate: {cert},
        connect_private_key: {key},
        enable_mtls: true,
        verify_name_on_connect: false,
      }},
    }},
  }},"#
        )
    });
    format!(
        r#"{{
  mode: "peer",
  listen: {{ endpoints: [{listen}], timeout_ms: 0 }},
  connect: {{
    endpoints: [{connect}],
    timeout_ms: 0,
    exit_on_failure: false,
    retry: {{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }},
  }},
  scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }}, delay: 0 }},{tls_block}
}}"#
    )
}

/// The session's configuration.
pub fn config(role: &Role, tls: Option<&TlsFiles>) -> Result<zenoh::Config, String> {
    zenoh::Config::from_json5(&json5(role, tls))
        .map_err(|e| format!("the Zenoh configuration: {e}"))
}

/// `s` as a JSON string.
fn serde_quote(s: &str) -> String {
    let escaped: String = s
        .chars()
        .flat_map(|c| match c {
            '"' | '\\' => vec!['\\', c],
            c => vec![c],
        })
        .collect();
    format!("\"{escaped}\"")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_hub_listens_a_spoke_connects_and_both_parse() {
        let hub = Role::Hub {
            listen: "tcp/127.0.0.1:7447".into(),
        };
        let spoke = Role::Spoke {
            connect: "tcp/127.0.0.1:7447".into(),
        };
        for role in [&hub, &spoke] {
            assert!(config(role, None).is_ok(), "{}", json5(role, None));
        }
        assert!(json5(&hub, None).contains(r#"listen: { endpoints: ["tcp/127.0.0.1:7447"]"#));
        assert!(json5(&spoke, None).contains(r#"endpoints: ["tcp/127.0.0.1:7447"],"#));
    }

    #[test]
    fn tls_turns_tcp_into_tls_and_requires_client_certificates() {
        let files = TlsFiles::of_host(Path::new("/x/certs"), "uav1");
        assert_eq!(files.cert, Path::new("/x/certs/uav1.pem"));
        let spoke = Role::Spoke {
            connect: "tcp/10.0.0.1:7447".into(),
        };
        let text = json5(&spoke, Some(&files));
        assert!(text.contains(r#""tls/10.0.0.1:7447""#), "{text}");
        assert!(text.contains("enable_mtls: true"), "{text}");
        assert!(
            text.contains(r#"root_ca_certificate: "/x/certs/ca.pem""#),
            "{text}"
        );
        assert!(config(&spoke, Some(&files)).is_ok());
        assert_eq!(endpoint("tls/a:1", false), "tls/a:1");
    }
}
