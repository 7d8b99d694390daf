//! The names of what a run's `/fault` channel records (docs/ARCHITECTURE.md §6): what a message
//! is ([`EventClass`]), its kind ([`EventKind`]: a fault kind, a lifecycle event or a
//! [`Reaction`]), and who saw it ([`EventSource`]). The record, the summary, `[[expect]]`'s
//! vocabulary ([`crate::expect::EVENT_NAMES`]) and the docs all take the names from here, so a
//! rule cannot name something the monitor never writes.

use std::fmt;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::msg::{FaultKind, LifecycleKind};

/// Writes the names of a string enum: `as_str`, `Display`, comparison with a name, `ALL`.
macro_rules! names {
    ($(#[$m:meta])* pub enum $ty:ident { $($(#[$vm:meta])* $v:ident = $name:literal,)* }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
        pub enum $ty {
            $($(#[$vm])* #[serde(rename = $name)] $v,)*
        }

        impl $ty {
            /// Every value, in the order of the enum.
            pub const ALL: &'static [$ty] = &[$(Self::$v,)*];

            /// The name the record writes.
            pub const fn as_str(self) -> &'static str {
                match self {
                    $(Self::$v => $name,)*
                }
            }

            /// The value called `name`.
            pub fn from_name(name: &str) -> Option<Self> {
                Self::ALL.iter().copied().find(|v| v.as_str() == name)
            }
        }

        impl fmt::Display for $ty {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.pad(self.as_str())
            }
        }

        impl AsRef<str> for $ty {
            fn as_ref(&self) -> &str {
                self.as_str()
            }
        }

        impl PartialEq<str> for $ty {
            fn eq(&self, other: &str) -> bool {
                self.as_str() == other
            }
        }

        impl PartialEq<&str> for $ty {
            fn eq(&self, other: &&str) -> bool {
                self.as_str() == *other
            }
        }
    };
}

names! {
    /// What a `/fault` message is (its `event`).
    pub enum EventClass {
        /// A fault injected from the timeline or live.
        Injection = "injection",
        /// A process ended or was restarted, or a link or side event (from the launchers and
        /// the tunnel).
        Process = "process",
        /// A reaction, derived by the monitor from what the plant and the agents publish.
        Reaction = "reaction",
    }
}

names! {
    /// Who sent or saw a `/fault` message (its `source`).
    pub enum EventSource {
        /// The scenario's `[[fault]]` timeline.
        Timeline = "timeline",
        /// `encircle inject`.
        Inject = "inject",
        /// A launcher, of a process it started.
        Launcher = "launcher",
        /// The tunnel of a run over hosts, of its link.
        Link = "link",
        /// A reaction the plant's flags show.
        Plant = "plant",
        /// A reaction an agent's setpoint shows.
        Agent = "agent",
        /// A reaction the monitor saw in the data itself, or of the plant's silence.
        Monitor = "monitor",
    }
}

names! {
    /// A reaction: what the monitor derives from what the plant and the agents publish.
    pub enum Reaction {
        /// The plant put the UAV in failsafe (its setpoints stopped or went stale).
        FailsafeEntered = "failsafe_entered",
        FailsafeLeft = "failsafe_left",
        /// The UAV left the formation (its agent was silent past the removal timeout).
        Removed = "removed",
        Rejoined = "rejoined",
        /// The UAV began its failsafe landing.
        Landing = "landing",
        Landed = "landed",
        TookOff = "took_off",
        /// The plant refused a setpoint (non-finite, or out of range).
        SetpointRejected = "setpoint_rejected",
        /// A published state was non-finite, out of range, frozen or flagged invalid.
        StateInvalid = "state_invalid",
        StateValidAgain = "state_valid_again",
        /// The agent held its command (its state was not usable).
        HoldEntered = "hold_entered",
        HoldLeft = "hold_left",
        /// The agent's solver gave no usable solution; it flew a fallback command.
        Fallback = "fallback",
        /// No state sample for the plant's timeout of wall time.
        PlantLost = "plant_lost",
        PlantBack = "plant_back",
        /// A reader refused a message (hostile input).
        InputRejected = "input_rejected",
        /// A UAV's misbehaviour tactic started or stopped (`[debug]`).
        TacticStarted = "tactic_started",
        TacticStopped = "tactic_stopped",
        /// Two UAVs came closer than the safety distance.
        NearMiss = "near_miss",
    }
}

/// The `kind` of a `/fault` message: an injected fault's, a lifecycle event's, or a reaction's.
/// Written as its name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EventKind {
    Fault(FaultKind),
    Lifecycle(LifecycleKind),
    Reaction(Reaction),
}

impl EventKind {
    /// The name the record writes.
    pub const fn as_str(self) -> &'static str {
        match self {
            Self::Fault(k) => k.name(),
            Self::Lifecycle(k) => k.name(),
            Self::Reaction(r) => r.as_str(),
        }
    }

    /// Every kind: the fault kinds, the lifecycle events, the reactions.
    pub fn all() -> impl Iterator<Item = EventKind> {
        (FaultKind::ALL.into_iter().map(Self::Fault))
            .chain(LifecycleKind::ALL.into_iter().map(Self::Lifecycle))
            .chain(Reaction::ALL.iter().map(|&r| Self::Reaction(r)))
    }

    /// The kind called `name`.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::all().find(|k| k.as_str() == name)
    }
}

impl From<FaultKind> for EventKind {
    fn from(k: FaultKind) -> Self {
        Self::Fault(k)
    }
}

impl From<LifecycleKind> for EventKind {
    fn from(k: LifecycleKind) -> Self {
        Self::Lifecycle(k)
    }
}

impl From<Reaction> for EventKind {
    fn from(r: Reaction) -> Self {
        Self::Reaction(r)
    }
}

impl fmt::Display for EventKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.pad(self.as_str())
    }
}

impl AsRef<str> for EventKind {
    fn as_ref(&self) -> &str {
        self.as_str()
    }
}

impl PartialEq<str> for EventKind {
    fn eq(&self, other: &str) -> bool {
        self.as_str() == other
    }
}

impl PartialEq<&str> for EventKind {
    fn eq(&self, other: &&str) -> bool {
        self.as_str() == *other
    }
}

impl Serialize for EventKind {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.as_str())
    }
}

impl<'de> Deserialize<'de> for EventKind {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = std::borrow::Cow::<'de, str>::deserialize(d)?;
        Self::from_name(&name).ok_or_else(|| {
            serde::de::Error::custom(format!(
                "unknown event kind `{name}`: not a fault kind, a lifecycle event or a reaction"
            ))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_is_its_serde_name_and_reads_back() {
        for k in EventKind::all() {
            let json = serde_json::to_value(k).unwrap();
            assert_eq!(json.as_str(), Some(k.as_str()));
            assert_eq!(serde_json::from_value::<EventKind>(json).unwrap(), k);
            assert_eq!(k.to_string(), k.as_str());
        }
        for r in Reaction::ALL {
            assert_eq!(serde_json::to_value(r).unwrap().as_str(), Some(r.as_str()));
        }
        for s in EventSource::ALL {
            assert_eq!(serde_json::to_value(s).unwrap().as_str(), Some(s.as_str()));
        }
        for c in EventClass::ALL {
            assert_eq!(serde_json::to_value(c).unwrap().as_str(), Some(c.as_str()));
        }
        let names: Vec<&str> = EventKind::all().map(EventKind::as_str).collect();
        let mut unique = names.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), names.len(), "one meaning per name: {names:?}");
        assert!(serde_json::from_str::<EventKind>("\"melt\"").is_err());
        assert!(EventKind::Reaction(Reaction::NearMiss) == "near_miss");
    }

    #[test]
    fn the_architecture_names_every_reaction() {
        let doc = include_str!("../../docs/ARCHITECTURE.md");
        for r in Reaction::ALL {
            assert!(
                doc.contains(&format!("`{r}`")),
                "docs/ARCHITECTURE.md §5 does not name `{r}`"
            );
        }
    }
}
