//! The one check of a fault against the run it is for, shared by the scenario's `[[fault]]`
//! timeline, `encircle inject` and the faults a campaign draws (each drawn scenario loads
//! through the scenario's checks). Each caller names the keys its own way: `fault[i].delay` in
//! a scenario, `--delay` on inject's command line.

use crate::deploy::Invalid;
use crate::msg::FaultKind;
use crate::scenario::{check, finite, non_negative, Mode, Scenario};

use super::spec::{Fault, FaultSpec, UavSelect, MAX_FAULT_DELAY};

impl FaultKind {
    /// Whether a fault of this kind must name one UAV: it stops or kills one agent's process,
    /// or one host.
    pub const fn needs_one_uav(self) -> bool {
        matches!(self, Self::AgentCrash | Self::AgentStall | Self::HostCrash)
    }

    /// Whether a fault of this kind lasts a `duration` > 0: every kind but the crashes, which
    /// last until a restart.
    pub const fn needs_duration(self) -> bool {
        !matches!(self, Self::AgentCrash | Self::PlantCrash | Self::HostCrash)
    }
}

impl Fault {
    /// Checks the fault against scenario `s`, in a fixed order (the first failure is the
    /// error): its window and UAV, what its kind needs from the run, its parameters' ranges,
    /// and that it kills no process of a bench's own. `key("uav")` names a key in the errors.
    pub fn validate(&self, s: &Scenario, key: &dyn Fn(&str) -> String) -> Result<(), Invalid> {
        self.validate_window(s, key)?;
        self.validate_kind(s, key)?;
        self.spec.validate(key)?;
        self.validate_external(s, key)
    }

    /// When and whom it hits: a start within the run, a duration ≥ 0, a UAV that exists.
    fn validate_window(&self, s: &Scenario, key: &dyn Fn(&str) -> String) -> Result<(), Invalid> {
        check(
            self.at.is_finite() && self.at >= 0.0 && self.at < s.timing.duration,
            &key("at"),
            || {
                format!(
                    "= {} is out of range: allowed 0 ≤ at < timing.duration = {} s",
                    self.at, s.timing.duration
                )
            },
        )?;
        non_negative(&key("duration"), self.duration)?;
        if let UavSelect::One(u) = self.uav {
            check(u < s.swarm.n, &key("uav"), || {
                format!(
                    "= {u} names a UAV that does not exist: allowed 0..{} or \"all\"",
                    s.swarm.n
                )
            })?;
        }
        Ok(())
    }

    /// What the kind needs from the run: state faults a single-UAV agent to apply them, process
    /// faults one UAV, a link cut a link, a plant crash a realtime clock to resume on; every
    /// kind but the crashes a duration > 0.
    fn validate_kind(&self, s: &Scenario, key: &dyn Fn(&str) -> String) -> Result<(), Invalid> {
        let kind = self.kind();
        if s.swarm.agents_per_process > 1 {
            check(
                !matches!(kind, FaultKind::StateDrop | FaultKind::StateDelay),
                &key("kind"),
                || {
                    format!(
                        "{kind:?} is applied by a single-UAV agent: it needs swarm.agents_per_process = 1"
                    )
                    .to_lowercase()
                },
            )?;
        }
        match kind {
            FaultKind::AgentCrash | FaultKind::AgentStall => {
                check(matches!(self.uav, UavSelect::One(_)), &key("uav"), || {
                    format!("{kind:?} needs one UAV: allowed 0..{}", s.swarm.n).to_lowercase()
                })?;
            }
            FaultKind::LinkCut => {
                s.deploy.check_cut(s.timing.mode, &key("kind"))?;
                if let UavSelect::One(u) = self.uav {
                    check(s.deploy.is_far(u), &key("uav"), || {
                        format!(
                            "= {u}: its agent runs on the plant's host, which has no link of its \
                             own to cut; name a UAV of another host, or \"all\""
                        )
                    })?;
                }
            }
            FaultKind::HostCrash => {
                let far = matches!(self.uav, UavSelect::One(u) if s.deploy.is_far(u));
                check(far, &key("uav"), || {
                    "= \"host_crash\" names a UAV whose agent runs on a host other than the \
                     plant's (deploy.host): that host crashes"
                        .into()
                })?;
            }
            FaultKind::PlantCrash => {
                check(s.timing.mode == Mode::Realtime, &key("kind"), || {
                    "= \"plant_crash\" needs timing.mode = \"realtime\": a lockstep run has no \
                     clock to resume on"
                        .into()
                })?;
            }
            _ => {}
        }
        check(
            !kind.needs_duration() || self.duration > 0.0,
            &key("duration"),
            || {
                format!(
                    "= {} is out of range: this kind needs a duration > 0 s",
                    self.duration
                )
            },
        )
    }

    /// No fault that kills a process the launcher did not start: a bench's own plant
    /// (`[plant] external`) or agents (`[swarm] external_agents`).
    fn validate_external(&self, s: &Scenario, key: &dyn Fn(&str) -> String) -> Result<(), Invalid> {
        let kills_external = match (self.kind(), self.uav) {
            (FaultKind::PlantCrash, _) => s.plant.external,
            (FaultKind::AgentCrash | FaultKind::AgentStall, UavSelect::One(u)) => {
                s.swarm.external_agents.contains(&u)
            }
            _ => false,
        };
        check(!kills_external, &key("kind"), || {
            format!(
                "{:?} hits a process of the bench's own, which the launcher did not start",
                self.kind()
            )
            .to_lowercase()
        })
    }
}

impl FaultSpec {
    /// The parameters' ranges: a probability in 0..=1, delays the delay lines can hold, finite
    /// noise ≥ 0, a finite bias and force.
    pub fn validate(&self, key: &dyn Fn(&str) -> String) -> Result<(), Invalid> {
        match *self {
            Self::SetpointDrop { probability } | Self::StateDrop { probability } => check(
                (0.0..=1.0).contains(&probability),
                &key("probability"),
                || format!("= {probability} is out of range: allowed 0..=1"),
            ),
            Self::SetpointDelay { delay, jitter } | Self::StateDelay { delay, jitter } => {
                non_negative(&key("delay"), delay)?;
                non_negative(&key("jitter"), jitter)?;
                check(delay + jitter <= MAX_FAULT_DELAY, &key("delay"), || {
                    format!(
                        "+ jitter = {} s is out of range: allowed ≤ {MAX_FAULT_DELAY} s",
                        delay + jitter
                    )
                })
            }
            Self::SensorNoise { sigma, sigma_v } => {
                non_negative(&key("sigma"), sigma)?;
                non_negative(&key("sigma_v"), sigma_v)
            }
            Self::SensorBias { bias } => bias.iter().try_for_each(|&v| finite(&key("bias"), v)),
            Self::WindGust { force, .. } => {
                force.iter().try_for_each(|&v| finite(&key("force"), v))
            }
            Self::AgentCrash
            | Self::AgentStall
            | Self::SensorStuck
            | Self::Garbage { .. }
            | Self::PlantCrash
            | Self::LinkCut
            | Self::HostCrash => Ok(()),
        }
    }
}
