//! Why an agent's own UAV is not live, said once. An agent whose own state is unusable holds its
//! last command or answers with a skip, which keeps the vehicles safe but is silent: a bench's
//! plant that forgets the `ACTIVE` flag, or stamps its entries with the wrong tick, sees its
//! vehicles sit in failsafe with no error anywhere. The agent now names the reason, once per
//! reason and UAV (docs/PROTOCOL.md, "What a bench sees when it gets one wrong").

use encircle_runtime::msg::{flags, UavState};

/// Why a UAV's own entry of a sample is unusable to its agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NotLive {
    /// The plant removed it from the swarm (its agent was gone too long, or it crashed).
    Removed,
    /// It is landing or on the ground (`plant.failsafe = "land"`): its setpoints stopped for
    /// `plant.landing.after`; a fresh one takes it off.
    Landed,
    /// `ACTIVE` is not set.
    Inactive,
    /// The plant flagged its state invalid.
    InvalidState,
    /// Its `stamp_tick` is not the sample's tick: a stuck sensor, or a plant that does not stamp.
    StaleStamp { stamp: u64, tick: u64 },
    /// Non-finite or out-of-range position or velocity.
    OutOfRange,
}

impl NotLive {
    /// The reason's bit, so that each is said once.
    fn bit(self) -> u8 {
        match self {
            Self::Removed => 1,
            Self::Inactive => 2,
            Self::InvalidState => 4,
            Self::StaleStamp { .. } => 8,
            Self::OutOfRange => 16,
            Self::Landed => 32,
        }
    }

    /// What it means, for the log.
    pub fn explain(self) -> String {
        match self {
            Self::Removed => "the plant removed it from the swarm (flag REMOVED)".into(),
            Self::Landed => {
                "the plant landed it (flag LANDING or LANDED): a fresh setpoint takes it off".into()
            }
            Self::Inactive => {
                "flag ACTIVE is not set: a plant sets it on every vehicle it flies".into()
            }
            Self::InvalidState => "the plant flagged its state invalid (INVALID_STATE)".into(),
            Self::StaleStamp { stamp, tick } => format!(
                "its stamp_tick {stamp} is not the sample's tick {tick}: a plant stamps each entry \
                 with the tick it was measured (a stuck sensor freezes it)"
            ),
            Self::OutOfRange => "its position or velocity is not finite or out of range".into(),
        }
    }
}

/// Why `u`, in the sample of tick `k`, is not live; `None` if it is. The same test the
/// controller applies before it uses its own state.
pub fn why_not_live(u: &UavState, k: u64) -> Option<NotLive> {
    if u.has(flags::REMOVED) {
        Some(NotLive::Removed)
    } else if u.has(flags::LANDING | flags::LANDED) {
        Some(NotLive::Landed)
    } else if !u.has(flags::ACTIVE) {
        Some(NotLive::Inactive)
    } else if u.has(flags::INVALID_STATE) {
        Some(NotLive::InvalidState)
    } else if u.stamp_tick != k {
        Some(NotLive::StaleStamp {
            stamp: u.stamp_tick,
            tick: k,
        })
    } else if !u.is_valid() {
        Some(NotLive::OutOfRange)
    } else {
        None
    }
}

/// The reasons already said, per UAV of a team (allocated once).
#[derive(Debug, Clone)]
pub struct Notices {
    said: Vec<u8>,
}

impl Notices {
    pub fn new(team_size: usize) -> Self {
        Self {
            said: vec![0; team_size],
        }
    }

    /// The reason the `j`-th UAV of the team is not live in this sample, if it is one not said
    /// before for it.
    pub fn first(&mut self, j: usize, u: &UavState, k: u64) -> Option<NotLive> {
        let why = why_not_live(u, k)?;
        let said = self.said.get_mut(j)?;
        if *said & why.bit() != 0 {
            return None;
        }
        *said |= why.bit();
        Some(why)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn live(k: u64) -> UavState {
        UavState {
            flags: flags::ACTIVE,
            stamp_tick: k,
            ..UavState::default()
        }
    }

    #[test]
    fn each_reason_is_named_and_said_once_per_uav() {
        let mut n = Notices::new(2);
        assert_eq!(n.first(0, &live(5), 5), None);
        let inactive = UavState {
            flags: 0,
            ..live(5)
        };
        assert_eq!(n.first(0, &inactive, 5), Some(NotLive::Inactive));
        assert_eq!(n.first(0, &inactive, 6), None, "said once");
        assert_eq!(n.first(1, &inactive, 6), Some(NotLive::Inactive), "per UAV");
        let stale = live(3);
        let why = n.first(0, &stale, 7).unwrap();
        assert_eq!(why, NotLive::StaleStamp { stamp: 3, tick: 7 });
        assert!(why.explain().contains("stamp_tick 3"), "{}", why.explain());
    }

    #[test]
    fn removal_comes_before_the_other_reasons() {
        let u = UavState {
            flags: flags::REMOVED,
            x: f64::NAN,
            ..UavState::default()
        };
        assert_eq!(why_not_live(&u, 9), Some(NotLive::Removed));
        let nan = UavState {
            x: f64::NAN,
            ..live(9)
        };
        assert_eq!(why_not_live(&nan, 9), Some(NotLive::OutOfRange));
    }
}
