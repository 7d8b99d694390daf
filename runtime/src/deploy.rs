//! `[deploy]`: a run over several hosts (docs/ARCHITECTURE.md §8). Each host is its own iceoryx2
//! domain; one of them holds the plant (with the monitor and the record), and every other host
//! runs the agents it lists and a tunnel that connects to the plant host's. The plant host's
//! tunnel listens, so the hosts form a star of Zenoh peers around it.
//!
//! Two forms are read:
//! - `[[deploy.host]]`, one table per host (`name`, `agents`, `plant`, `endpoint`, `netns`);
//! - the two-side form (`far_agents`, `listen`, `connect`, `netns`), sugar for two hosts, `near`
//!   (the plant's) and `far`, which [`Deploy::normalize`] turns into the first form when the
//!   scenario is loaded: every process then sees hosts only.
//!
//! Each setting's doc says its default and range; [`Deploy::validate`], below the types, checks
//! them in the order they are declared, naming the key.

use serde::{Deserialize, Serialize};

use crate::scenario::{check, positive, Mode};

/// The longest host name: it names the host's domain (`<run id>.<name>`), its `--host` and its
/// certificate's files.
pub const MAX_HOST_NAME: usize = 16;

/// The most hosts a deployment has (the launcher keeps their readiness in a 64-bit mask).
pub const MAX_HOSTS: usize = 64;

/// The name the two-side form gives the plant's host.
pub const NEAR: &str = "near";
/// The name the two-side form gives the other host (its domain is `<run id>.far`).
pub const FAR: &str = "far";

/// `[deploy]`: the hosts of a run. No host (the default): the whole run on this one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Deploy {
    /// `[[deploy.host]]`: the run's hosts, exactly one with `plant = true`, at most
    /// [`MAX_HOSTS`]. Default: none.
    pub host: Vec<Host>,
    /// Two-side form: the UAVs whose agents run on the far host. Default: none (no link).
    /// Each an existing UAV, once; not with `[[deploy.host]]`.
    pub far_agents: Vec<usize>,
    /// Two-side form: where the plant host's tunnel listens. Default `tcp/127.0.0.1:7447`.
    pub listen: String,
    /// Two-side form: where the far host's tunnel connects. Default: empty, `listen`.
    pub connect: String,
    /// Two-side form: the far host's network namespace. Default: empty, the host's own.
    pub netns: String,
    /// How long a host waits for the others, s: the plant's launcher for every host to come up,
    /// another host for the plant's first state (and, later, for any state). Default 30, > 0.
    pub connect_timeout: f64,
    /// The plant's launcher starts every other host on this machine, each in its `netns` if
    /// set. Off: each is started with `encircle run --host NAME`, with the same run id, on its
    /// own machine. Default on.
    pub start_far: bool,
    /// TLS with mutual authentication on the link. Default `auto`: on when an endpoint is not
    /// loopback.
    pub tls: Tls,
    /// The directory of the run's certificate authority and certificates (`encircle certs`):
    /// `ca.pem`, and for each host `<name>.pem` and `<name>.key`. Default: empty, the plant's
    /// launcher makes them in the run's private directory (every host started here). A host
    /// started with `--host` needs them.
    pub certs: String,
}

/// One `[[deploy.host]]`: a machine of the run (or a network namespace of this one).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Host {
    /// 1 to [`MAX_HOST_NAME`] characters of `A-Z a-z 0-9 - _`, unique. Required.
    pub name: String,
    /// The UAVs whose agents run here: existing UAVs, each on one host only, whole agent hosts
    /// when `swarm.agents_per_process` > 1. The plant's host also runs every agent no host
    /// lists; every other host at least one. Default: none.
    pub agents: Vec<usize>,
    /// The plant, the monitor and the record run here. Exactly one host. Default off.
    pub plant: bool,
    /// The plant's host: where its tunnel listens (`tcp/ADDRESS:PORT`; port 0: a free one that
    /// its launcher picks, when it starts every host). Another host: where it reaches the
    /// plant's (default: empty, the plant host's endpoint).
    pub endpoint: String,
    /// Start this host in this network namespace (made beforehand, `ip netns add`) when the
    /// plant's launcher starts it. Default: empty, the machine's. Letters, digits, - and _.
    pub netns: String,
}

/// `deploy.tls`: whether the link authenticates its peers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Tls {
    /// On when an endpoint is not loopback: a link that only this machine can reach needs no
    /// certificates.
    #[default]
    Auto,
    /// Always: Zenoh's TLS transport, each side showing a certificate of the run's CA.
    On,
    /// Never: plain TCP, open to anyone who reaches the endpoint.
    Off,
}

impl Default for Deploy {
    fn default() -> Self {
        Self {
            host: Vec::new(),
            far_agents: Vec::new(),
            listen: "tcp/127.0.0.1:7447".into(),
            connect: String::new(),
            netns: String::new(),
            connect_timeout: 30.0,
            start_far: true,
            tls: Tls::Auto,
            certs: String::new(),
        }
    }
}

/// A setting that does not hold: the dotted key and what is wrong.
pub type Invalid = (String, String);

/// What validation needs of the rest of the scenario.
#[derive(Debug, Clone, Copy)]
pub struct Context<'a> {
    /// `swarm.n`.
    pub n: usize,
    /// `swarm.agents_per_process`.
    pub batch: usize,
    pub mode: Mode,
    /// `swarm.external_agents`.
    pub external: &'a [usize],
}

impl Deploy {
    /// Whether the run spans more than one host.
    pub fn is_split(&self) -> bool {
        self.host.len() > 1
    }

    /// The index of the plant's host in [`Deploy::host`] (0 when there is no deployment).
    pub fn plant_index(&self) -> usize {
        self.host.iter().position(|h| h.plant).unwrap_or(0)
    }

    /// The plant's host, if the run has hosts.
    pub fn plant_host(&self) -> Option<&Host> {
        self.host.get(self.plant_index())
    }

    /// The host (an index in [`Deploy::host`]) that runs the agent of `uav`: the one that
    /// lists it, else the plant's.
    pub fn host_of(&self, uav: usize) -> usize {
        (self.host.iter())
            .position(|h| h.agents.contains(&uav))
            .unwrap_or_else(|| self.plant_index())
    }

    /// Whether the agent of `uav` runs on a host other than the plant's.
    pub fn is_far(&self, uav: usize) -> bool {
        self.is_split() && self.host_of(uav) != self.plant_index()
    }

    /// The UAVs, of `0..n`, whose agents run on `host` (the plant's also runs those no host
    /// lists).
    pub fn uavs_of(&self, host: usize, n: usize) -> Vec<usize> {
        (0..n).filter(|&u| self.host_of(u) == host).collect()
    }

    /// The UAVs whose agents run on a host other than the plant's.
    pub fn far_uavs(&self, n: usize) -> Vec<usize> {
        (0..n).filter(|&u| self.is_far(u)).collect()
    }

    /// The host named `name`, with its index.
    pub fn find(&self, name: &str) -> Option<(usize, &Host)> {
        self.host.iter().enumerate().find(|(_, h)| h.name == name)
    }

    /// The hosts other than the plant's, with their indices.
    pub fn far_hosts(&self) -> impl Iterator<Item = (usize, &Host)> {
        let plant = self.plant_index();
        self.host
            .iter()
            .enumerate()
            .filter(move |(i, _)| *i != plant)
    }

    /// Where the plant host's tunnel listens (empty without hosts).
    pub fn listen_endpoint(&self) -> &str {
        self.plant_host().map_or("", |h| h.endpoint.as_str())
    }

    /// Where the tunnel of `host` connects: its own endpoint, or the plant host's.
    pub fn connect_endpoint(&self, host: usize) -> &str {
        match self.host.get(host) {
            Some(h) if !h.endpoint.is_empty() && !h.plant => &h.endpoint,
            _ => self.listen_endpoint(),
        }
    }

    /// Whether the link runs TLS: `tls = "on"`, or `auto` with an endpoint that is not loopback.
    pub fn tls_on(&self) -> bool {
        match self.tls {
            Tls::On => true,
            Tls::Off => false,
            Tls::Auto => (0..self.host.len())
                .map(|i| self.connect_endpoint(i))
                .chain([self.listen_endpoint()])
                .any(|ep| !is_loopback(ep)),
        }
    }

    /// The two-side form as two hosts: `near` (the plant's, listening on `listen`, with every
    /// agent not in `far_agents`) and `far` (its agents, reaching `connect` or `listen`, in
    /// `netns`). The sugar's fields then go back to their defaults, so that the resolved
    /// scenario reads the same when it is loaded again. A no-op for the host form.
    pub fn normalize(&mut self) {
        if self.far_agents.is_empty() {
            return;
        }
        let d = Deploy::default();
        let near = Host {
            name: NEAR.into(),
            agents: Vec::new(),
            plant: true,
            endpoint: std::mem::replace(&mut self.listen, d.listen),
            netns: String::new(),
        };
        let far = Host {
            name: FAR.into(),
            agents: std::mem::take(&mut self.far_agents),
            plant: false,
            endpoint: std::mem::take(&mut self.connect),
            netns: std::mem::take(&mut self.netns),
        };
        self.host = vec![near, far];
    }

    /// Checks the two-side form's keys, before [`Deploy::normalize`] (so that its mistakes are
    /// named by its keys).
    pub fn validate_two_sides(&self, cx: Context<'_>) -> Result<(), Invalid> {
        if self.far_agents.is_empty() {
            let d = Deploy::default();
            for (key, set) in [
                ("deploy.listen", self.listen != d.listen),
                ("deploy.connect", !self.connect.is_empty()),
                ("deploy.netns", !self.netns.is_empty()),
            ] {
                check(!set || self.host.is_empty(), key, || {
                    "belongs to the two-side form (deploy.far_agents); with [[deploy.host]] each \
                     host has its own endpoint and netns"
                        .into()
                })?;
            }
            return Ok(());
        }
        check(self.host.is_empty(), "deploy.far_agents", || {
            "the two-side form cannot be combined with [[deploy.host]]: list the far agents \
             in a host of their own"
                .into()
        })?;
        uav_list("deploy.far_agents", &self.far_agents, cx.n, &mut Vec::new())?;
        endpoint("deploy.listen", &self.listen, false)?;
        endpoint("deploy.connect", &self.connect, true)?;
        netns("deploy.netns", &self.netns)
    }

    /// Checks the hosts (after [`Deploy::normalize`]) and the settings of both forms, in the
    /// order they are declared.
    pub fn validate(&self, cx: Context<'_>) -> Result<(), Invalid> {
        self.validate_hosts(cx)?;
        positive("deploy.connect_timeout", self.connect_timeout)?;
        if !self.is_split() {
            return Ok(());
        }
        if self.tls == Tls::Off {
            for (i, h) in self.host.iter().enumerate() {
                check(
                    !h.endpoint.starts_with("tls/"),
                    &host_key(i, "endpoint"),
                    || "is a tls/ endpoint, and deploy.tls = \"off\"".into(),
                )?;
            }
        }
        check(
            !cx.external.iter().any(|&u| self.is_far(u)),
            "swarm.external_agents",
            || "a bench's own agent runs beside the plant: it cannot be on another host".into(),
        )
    }

    fn validate_hosts(&self, cx: Context<'_>) -> Result<(), Invalid> {
        if self.host.is_empty() {
            return Ok(());
        }
        let plants = self.host.iter().filter(|h| h.plant).count();
        check(plants == 1, "deploy.host", || {
            format!("{plants} hosts have plant = true: exactly one holds the plant")
        })?;
        check(self.host.len() >= 2, "deploy.host", || {
            "one host is no deployment: list at least one host beside the plant's, or none".into()
        })?;
        check(self.host.len() <= MAX_HOSTS, "deploy.host", || {
            format!("{} hosts: allowed at most {MAX_HOSTS}", self.host.len())
        })?;
        let mut seen = Vec::new();
        for (i, h) in self.host.iter().enumerate() {
            host_name(i, h, &self.host[..i])?;
            uav_list(&host_key(i, "agents"), &h.agents, cx.n, &mut seen)?;
            check(
                h.plant || !h.agents.is_empty(),
                &host_key(i, "agents"),
                || {
                    format!(
                        "host {:?} runs no agent: a host beside the plant's needs one",
                        h.name
                    )
                },
            )?;
            endpoint(&host_key(i, "endpoint"), &h.endpoint, !h.plant)?;
            check(
                h.plant || !h.endpoint.ends_with(":0"),
                &host_key(i, "endpoint"),
                || "port 0 is for the plant's host only (its launcher picks the port)".into(),
            )?;
            netns(&host_key(i, "netns"), &h.netns)?;
            check(
                h.plant || h.netns.is_empty() || self.start_far,
                &host_key(i, "netns"),
                || "is for a host the plant's launcher starts (deploy.start_far)".into(),
            )?;
            check(
                !h.plant || h.netns.is_empty(),
                &host_key(i, "netns"),
                || "the plant's host is where `encircle run` runs: it has no namespace".into(),
            )?;
        }
        self.validate_groups(cx)
    }

    /// With agent hosts (`swarm.agents_per_process` = K > 1), each host runs whole ones: the
    /// UAVs of one setpoint service are on one host.
    fn validate_groups(&self, cx: Context<'_>) -> Result<(), Invalid> {
        if cx.batch <= 1 {
            return Ok(());
        }
        for a in (0..cx.n).step_by(cx.batch) {
            let b = (a + cx.batch).min(cx.n);
            let host = self.host_of(a);
            if let Some(u) = (a..b).find(|&u| self.host_of(u) != host) {
                let key = host_key(self.host_of(u).max(host), "agents");
                return Err((
                    key,
                    format!(
                        "UAVs {a}..{b} are one agent host (swarm.agents_per_process = {}): \
                         they run on one host, and UAV {u} is on another",
                        cx.batch
                    ),
                ));
            }
        }
        Ok(())
    }

    /// What the mode allows: a lockstep run waits for every answer, so a link that is cut
    /// would stall it.
    pub fn check_cut(&self, mode: Mode, key: &str) -> Result<(), Invalid> {
        check(self.is_split(), key, || {
            "= \"link_cut\" needs a link: the run has no hosts (deploy.host)".into()
        })?;
        check(mode == Mode::Realtime, key, || {
            "= \"link_cut\" needs timing.mode = \"realtime\": a lockstep plant waits for every \
             answer, and would stall on the cut"
                .into()
        })
    }
}

/// `deploy.host[i].key`.
pub fn host_key(i: usize, key: &str) -> String {
    format!("deploy.host[{i}].{key}")
}

/// The domain key of host `name` of run `run_id`: the plant's is the run id itself.
pub fn host_domain_key(run_id: &str, name: &str) -> String {
    format!("{run_id}.{name}")
}

/// Whether endpoint `ep` (`proto/address:port`) names this machine's loopback.
pub fn is_loopback(ep: &str) -> bool {
    let Some((_, addr)) = ep.split_once('/') else {
        return false;
    };
    let host = match addr.rsplit_once(':') {
        Some((h, _)) => h.trim_start_matches('[').trim_end_matches(']'),
        None => addr,
    };
    host == "localhost"
        || host == "::1"
        || host
            .parse::<std::net::Ipv4Addr>()
            .is_ok_and(|a| a.is_loopback())
}

/// The port of endpoint `ep`, if it names one.
pub fn port_of(ep: &str) -> Option<u16> {
    ep.rsplit_once(':')?.1.parse().ok()
}

/// `ep` with its port replaced by `port`.
pub fn with_port(ep: &str, port: u16) -> String {
    match ep.rsplit_once(':') {
        Some((head, _)) => format!("{head}:{port}"),
        None => ep.to_string(),
    }
}

fn host_name(i: usize, h: &Host, before: &[Host]) -> Result<(), Invalid> {
    let key = host_key(i, "name");
    let n = &h.name;
    check(
        !n.is_empty()
            && n.len() <= MAX_HOST_NAME
            && n.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_'),
        &key,
        || {
            format!(
                "= {n:?} is not a host name: allowed 1 to {MAX_HOST_NAME} of A-Z, a-z, 0-9, - and _"
            )
        },
    )?;
    check(!before.iter().any(|b| b.name == *n), &key, || {
        format!("= {n:?} names two hosts")
    })
}

/// UAVs that exist, each listed once here and on no host before (`seen`).
fn uav_list(key: &str, list: &[usize], n: usize, seen: &mut Vec<usize>) -> Result<(), Invalid> {
    for (i, &u) in list.iter().enumerate() {
        check(u < n, key, || {
            format!("[{i}] = {u} names a UAV that does not exist: allowed 0..{n}")
        })?;
        check(!seen.contains(&u), key, || {
            format!("[{i}] = {u} is listed twice")
        })?;
        seen.push(u);
    }
    Ok(())
}

/// A Zenoh endpoint `tcp/ADDRESS:PORT` or `tls/ADDRESS:PORT` (empty when `may_be_empty`).
fn endpoint(key: &str, ep: &str, may_be_empty: bool) -> Result<(), Invalid> {
    if ep.is_empty() && may_be_empty {
        return Ok(());
    }
    let ok = ep.split_once('/').is_some_and(|(proto, addr)| {
        matches!(proto, "tcp" | "tls")
            && addr
                .rsplit_once(':')
                .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok())
    });
    check(ok, key, || {
        format!("= {ep:?} is not a Zenoh endpoint: allowed \"tcp/ADDRESS:PORT\" or \"tls/ADDRESS:PORT\"")
    })
}

fn netns(key: &str, ns: &str) -> Result<(), Invalid> {
    check(
        ns.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_'),
        key,
        || format!("= {ns:?} is not a namespace name: allowed letters, digits, - and _"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn host(name: &str, agents: &[usize], plant: bool, endpoint: &str) -> Host {
        Host {
            name: name.into(),
            agents: agents.to_vec(),
            plant,
            endpoint: endpoint.into(),
            netns: String::new(),
        }
    }

    fn cx(n: usize, batch: usize) -> Context<'static> {
        Context {
            n,
            batch,
            mode: Mode::Realtime,
            external: &[],
        }
    }

    #[test]
    fn the_two_side_form_is_two_hosts_and_normalizing_twice_changes_nothing() {
        let mut d = Deploy {
            far_agents: vec![1, 2],
            connect: "tcp/10.0.0.1:7447".into(),
            netns: "ns1".into(),
            ..Deploy::default()
        };
        d.normalize();
        assert_eq!(d.host.len(), 2);
        assert_eq!(d.host[0].name, NEAR);
        assert!(d.host[0].plant && !d.host[1].plant);
        assert_eq!(d.host[1].agents, [1, 2]);
        assert_eq!(d.listen_endpoint(), "tcp/127.0.0.1:7447");
        assert_eq!(d.connect_endpoint(1), "tcp/10.0.0.1:7447");
        assert_eq!(d.host[1].netns, "ns1");
        assert!(d.far_agents.is_empty() && d.connect.is_empty() && d.netns.is_empty());
        let again = {
            let mut e = d.clone();
            e.normalize();
            e
        };
        assert_eq!(again, d);
        assert_eq!(d.uavs_of(0, 3), [0]);
        assert_eq!(d.far_uavs(3), [1, 2]);
        assert!(d.is_far(2) && !d.is_far(0));
    }

    #[test]
    fn unlisted_agents_run_on_the_plants_host_and_each_host_on_its_endpoint() {
        let d = Deploy {
            host: vec![
                host("a", &[0], false, ""),
                host("sim", &[], true, "tcp/0.0.0.0:7447"),
                host("b", &[2], false, "tcp/10.1.1.1:7447"),
            ],
            ..Deploy::default()
        };
        assert_eq!(d.plant_index(), 1);
        assert_eq!((d.host_of(0), d.host_of(1), d.host_of(2)), (0, 1, 2));
        assert_eq!(d.connect_endpoint(0), "tcp/0.0.0.0:7447");
        assert_eq!(d.connect_endpoint(2), "tcp/10.1.1.1:7447");
        assert_eq!(d.far_hosts().map(|(i, _)| i).collect::<Vec<_>>(), [0, 2]);
        assert!(d.tls_on(), "0.0.0.0 is not loopback");
        assert!(d.validate(cx(3, 1)).is_ok());
    }

    #[test]
    fn tls_is_on_by_default_only_beyond_loopback() {
        let two = |ep: &str| Deploy {
            host: vec![host("p", &[], true, ep), host("q", &[0], false, "")],
            ..Deploy::default()
        };
        assert!(!two("tcp/127.0.0.1:7447").tls_on());
        assert!(!two("tcp/localhost:7447").tls_on());
        assert!(!two("tcp/[::1]:7447").tls_on());
        assert!(two("tcp/10.0.0.1:7447").tls_on());
        let off = Deploy {
            tls: Tls::Off,
            ..two("tcp/10.0.0.1:7447")
        };
        assert!(!off.tls_on());
        let on = Deploy {
            tls: Tls::On,
            ..two("tcp/127.0.0.1:7447")
        };
        assert!(on.tls_on());
        assert_eq!(port_of("tcp/127.0.0.1:7447"), Some(7447));
        assert_eq!(with_port("tcp/127.0.0.1:0", 9), "tcp/127.0.0.1:9");
    }

    #[test]
    fn hosts_are_checked_and_the_key_names_what_is_wrong() {
        let base = || Deploy {
            host: vec![
                host("sim", &[], true, "tcp/127.0.0.1:7447"),
                host("u1", &[1], false, ""),
                host("u2", &[2], false, ""),
            ],
            ..Deploy::default()
        };
        assert!(base().validate(cx(3, 1)).is_ok());
        let cases: Vec<(Box<dyn Fn(&mut Deploy)>, &str, &str)> = vec![
            (
                Box::new(|d| d.host[1].plant = true),
                "deploy.host",
                "exactly one",
            ),
            (
                Box::new(|d| d.host.truncate(1)),
                "deploy.host",
                "at least one host",
            ),
            (
                Box::new(|d| d.host[2].name = "u1".into()),
                "deploy.host[2].name",
                "two hosts",
            ),
            (
                Box::new(|d| d.host[1].name = "a b".into()),
                "deploy.host[1].name",
                "host name",
            ),
            (
                Box::new(|d| d.host[2].agents = vec![1]),
                "deploy.host[2].agents",
                "twice",
            ),
            (
                Box::new(|d| d.host[2].agents = vec![3]),
                "deploy.host[2].agents",
                "does not exist",
            ),
            (
                Box::new(|d| d.host[2].agents.clear()),
                "deploy.host[2].agents",
                "runs no agent",
            ),
            (
                Box::new(|d| d.host[0].endpoint = "127.0.0.1:7447".into()),
                "deploy.host[0].endpoint",
                "Zenoh endpoint",
            ),
            (
                Box::new(|d| d.host[1].endpoint = "tcp/1.2.3.4:0".into()),
                "deploy.host[1].endpoint",
                "port 0",
            ),
            (
                Box::new(|d| d.host[0].netns = "ns".into()),
                "deploy.host[0].netns",
                "no namespace",
            ),
            (
                Box::new(|d| d.connect_timeout = 0.0),
                "deploy.connect_timeout",
                "> 0",
            ),
        ];
        for (change, key, says) in cases {
            let mut d = base();
            change(&mut d);
            let (k, msg) = d.validate(cx(3, 1)).unwrap_err();
            assert_eq!(k, key, "{msg}");
            assert!(msg.contains(says), "{key}: {msg}");
        }
    }

    #[test]
    fn agent_hosts_stay_whole_on_one_host() {
        let d = Deploy {
            host: vec![
                host("sim", &[], true, "tcp/127.0.0.1:7447"),
                host("h", &[2, 3], false, ""),
            ],
            ..Deploy::default()
        };
        assert!(d.validate(cx(6, 2)).is_ok());
        let split = Deploy {
            host: vec![
                host("sim", &[], true, "tcp/127.0.0.1:7447"),
                host("h", &[3], false, ""),
            ],
            ..Deploy::default()
        };
        let (key, msg) = split.validate(cx(6, 2)).unwrap_err();
        assert_eq!(key, "deploy.host[1].agents");
        assert!(msg.contains("UAVs 2..4 are one agent host"), "{msg}");
    }

    #[test]
    fn the_two_forms_do_not_mix() {
        let d = Deploy {
            far_agents: vec![1],
            host: vec![host("sim", &[], true, "tcp/127.0.0.1:7447")],
            ..Deploy::default()
        };
        let (key, msg) = d.validate_two_sides(cx(3, 1)).unwrap_err();
        assert_eq!(key, "deploy.far_agents");
        assert!(msg.contains("cannot be combined"), "{msg}");
        let d = Deploy {
            connect: "tcp/1.2.3.4:1".into(),
            host: vec![host("sim", &[], true, "tcp/127.0.0.1:7447")],
            ..Deploy::default()
        };
        assert_eq!(
            d.validate_two_sides(cx(3, 1)).unwrap_err().0,
            "deploy.connect"
        );
    }
}
