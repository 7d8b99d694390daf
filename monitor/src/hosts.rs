//! Each host's figures of a run over hosts, for the summary: its agents' round trips and the
//! transport's share taken together, their misses, their failsafe entries and recoveries, and
//! the faults of the host with the formation's recovery after each. Pure.

use encircle_record::{FaultReport, HostFault, HostReport, UavRef};
use encircle_runtime::deploy::Deploy;
use encircle_runtime::msg::FaultKind;
use encircle_runtime::timing::{LatencySummary, TimingSummary};

/// The reports of `deploy`'s hosts (none for a run on one host). `merged` gives the round trip
/// and transport of a set of UAVs' agents taken together; `failsafe` each UAV's failsafe
/// entries and exits.
pub(crate) fn reports(
    deploy: &Deploy,
    timing: &TimingSummary,
    merged: impl Fn(&[usize]) -> (LatencySummary, LatencySummary),
    failsafe: &[[u64; 2]],
    faults: &[FaultReport],
) -> Vec<HostReport> {
    if !deploy.is_split() {
        return Vec::new();
    }
    let n = timing.agents.len();
    let plant = deploy.plant_index();
    (deploy.host.iter().enumerate())
        .map(|(i, h)| {
            let uavs = deploy.uavs_of(i, n);
            let (round_trip, transport) = merged(&uavs);
            let agents = || uavs.iter().filter_map(|&u| timing.agents.get(u));
            let counts = |side: usize| -> u64 {
                uavs.iter()
                    .filter_map(|&u| failsafe.get(u))
                    .map(|c| c[side])
                    .sum()
            };
            HostReport {
                name: h.name.clone(),
                plant: i == plant,
                round_trip,
                transport,
                inner_releases: agents().map(|a| a.inner.releases).sum(),
                inner_misses: agents().map(|a| a.inner.misses).sum(),
                mpc_releases: agents().map(|a| a.mpc.releases).sum(),
                mpc_misses: agents().map(|a| a.mpc.misses).sum(),
                failsafe_entries: counts(0),
                recoveries: counts(1),
                faults: host_faults(deploy, i, i == plant, faults),
                uavs,
            }
        })
        .collect()
}

/// The faults of host `i`: of one of its UAVs (a host's crash and a cut of its link name one),
/// and, for a host other than the plant's, the cuts of every host's link.
fn host_faults(deploy: &Deploy, i: usize, plant: bool, faults: &[FaultReport]) -> Vec<HostFault> {
    let link_cut = FaultKind::LinkCut.name();
    (faults.iter())
        .filter(|f| match f.uav {
            UavRef::One(u) => deploy.host_of(u as usize) == i,
            UavRef::All => !plant && f.kind == link_cut,
            UavRef::Plant => false,
        })
        .map(|f| HostFault {
            kind: f.kind.clone(),
            at: f.at,
            recovery_s: f.recovery.recovery_s,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use encircle_runtime::scenario::ScenarioSource;
    use encircle_runtime::timing::AgentTimingSummary;

    #[test]
    fn each_host_sums_its_agents_and_takes_its_faults() {
        let text = "[timing]\nmode = \"realtime\"\n\
            [[deploy.host]]\nname = \"sim\"\nplant = true\nendpoint = \"tcp/127.0.0.1:7447\"\n\
            [[deploy.host]]\nname = \"u1\"\nagents = [1]\n\
            [[deploy.host]]\nname = \"u2\"\nagents = [2]\n";
        let s = ScenarioSource::from_str("h.toml", text)
            .unwrap()
            .load()
            .unwrap();
        let mut timing = TimingSummary::default();
        for u in 0..3 {
            let mut a = AgentTimingSummary {
                uav: u,
                ..Default::default()
            };
            a.inner.releases = 100;
            a.inner.misses = u as u64;
            timing.agents.push(a);
        }
        let merged = |uavs: &[usize]| {
            let rt = LatencySummary {
                count: uavs.len() as u64,
                ..Default::default()
            };
            (rt, LatencySummary::default())
        };
        let fault = |kind: FaultKind, uav| FaultReport {
            source: "timeline".into(),
            kind: kind.name().into(),
            uav,
            at: 20.0,
            duration: 1.0,
            params: [0.0; 4],
            seed: 1,
            applied: true,
            recovery: Default::default(),
        };
        let faults = [
            fault(FaultKind::LinkCut, UavRef::One(2)),
            fault(FaultKind::LinkCut, UavRef::All),
        ];
        let failsafe = [[0, 0], [1, 1], [2, 1]];
        let r = reports(&s.deploy, &timing, merged, &failsafe, &faults);
        assert_eq!(r.len(), 3);
        assert_eq!(
            (r[0].name.as_str(), r[0].plant, &r[0].uavs[..]),
            ("sim", true, &[0][..])
        );
        assert_eq!((r[2].inner_misses, r[2].inner_releases), (2, 100));
        assert_eq!((r[2].failsafe_entries, r[2].recoveries), (2, 1));
        assert_eq!(r[1].round_trip.count, 1);
        assert!(
            r[0].faults.is_empty(),
            "the plant's host has no link of its own"
        );
        assert_eq!(r[1].faults.len(), 1, "every host's cut");
        assert_eq!(r[2].faults.len(), 2, "its own cut, and every host's");
    }
}
