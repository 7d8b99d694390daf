//! What a run over hosts needs before its children start, decided by its launcher: the plant
//! host's port when the scenario leaves it to the launcher (`:0`), and the run's certificates
//! when the link runs TLS and the scenario names none. Both end up in the resolved scenario that
//! every process of every host reads, so that all of them agree.

use std::net::TcpListener;
use std::path::Path;
use std::process::Command;

use encircle_runtime::deploy::{port_of, with_port};
use encircle_runtime::scenario::{FaultKind, Scenario, UavSelect};
use encircle_runtime::service::Domain;

use super::plan::Side;
use super::spawn::Spawner;
use super::supervise::HostCrashes;

/// The scenario this launcher's children read: `scenario` with a free port for a `:0` endpoint
/// and the run's certificates for a link that runs TLS, both made here when this is the plant's
/// host and it starts every other host; an error that says what to do otherwise.
pub fn prepare(
    scenario: &Scenario,
    domain: &Domain,
    side: &Side,
    spawner: &Spawner,
) -> Result<Scenario, String> {
    let mut s = scenario.clone();
    let Some(link) = side.link() else {
        return Ok(s);
    };
    let starts_all = matches!(side, Side::Near(l) if l.start_hosts);
    let d = &mut s.deploy;
    let plant = d.plant_index();
    let listen = d.host[plant].endpoint.clone();
    if port_of(&listen) == Some(0) {
        if !starts_all {
            return Err(format!(
                "deploy.host[{plant}].endpoint = {listen:?}: port 0 lets the plant's launcher \
                 pick the port, which it can only do when it starts every host itself; give \
                 the port"
            ));
        }
        d.host[plant].endpoint = with_port(&listen, free_port(&listen)?);
    }
    if d.tls_on() && d.certs.is_empty() {
        if !starts_all {
            return Err(format!(
                "host {:?}: the link runs TLS (deploy.tls = {:?}, and an endpoint is not \
                 loopback), and deploy.certs names no certificates: make them once with \
                 `encircle certs SCENARIO --out DIR`, copy DIR to every host, and set \
                 deploy.certs = DIR",
                link.name, d.tls
            ));
        }
        let dir = domain.run_dir().file("certs");
        domain
            .run_dir()
            .ensure(domain.key())
            .map_err(|e| e.to_string())?;
        let names: Vec<String> = d.host.iter().map(|h| h.name.clone()).collect();
        make_certs(spawner.tunnel(), &dir, domain.run_id(), &names)?;
        d.certs = dir.to_string_lossy().into_owned();
    }
    Ok(s)
}

/// A TCP port free a moment ago on the address of endpoint `ep`.
fn free_port(ep: &str) -> Result<u16, String> {
    let addr = ep.split_once('/').map_or(ep, |(_, a)| a);
    let host = addr.rsplit_once(':').map_or(addr, |(h, _)| h);
    let bind = format!("{}:0", host.trim_start_matches('[').trim_end_matches(']'));
    let l =
        TcpListener::bind(&bind).map_err(|e| format!("cannot find a free port on {bind}: {e}"))?;
    l.local_addr()
        .map(|a| a.port())
        .map_err(|e| format!("cannot find a free port on {bind}: {e}"))
}

/// Makes the run's CA and a certificate per host in `dir`, with `encircle-tunnel certs`.
pub fn make_certs(tunnel: &Path, dir: &Path, run: &str, hosts: &[String]) -> Result<(), String> {
    let mut cmd = Command::new(tunnel);
    cmd.arg("certs").arg("--out").arg(dir).args(["--run", run]);
    for h in hosts {
        cmd.args(["--host", h]);
    }
    let out = cmd
        .output()
        .map_err(|e| format!("cannot run {}: {e}", tunnel.display()))?;
    if !out.status.success() {
        return Err(format!(
            "cannot make the run's certificates: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    Ok(())
}

/// Another host's planned crashes (`host_crash` of one of its UAVs), for its launcher.
pub fn host_crashes(scenario: &Scenario, side: &Side) -> HostCrashes {
    let Side::Far(link) = side else {
        return HostCrashes::default();
    };
    let own: Vec<u32> = (scenario
        .deploy
        .uavs_of(link.host, scenario.swarm.n)
        .into_iter())
    .map(|u| u as u32)
    .collect();
    let mut at_ns: Vec<u64> = (scenario.fault.iter())
        .filter(|f| f.kind() == FaultKind::HostCrash)
        .filter(|f| matches!(f.uav, UavSelect::One(u) if own.contains(&(u as u32))))
        .map(|f| (f.at * 1e9).round() as u64)
        .collect();
    at_ns.sort_unstable();
    HostCrashes {
        at_ns,
        own,
        tick_ns: scenario.tick_ns(),
    }
}
