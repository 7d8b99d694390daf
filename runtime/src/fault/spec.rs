//! What a fault is (docs/ARCHITECTURE.md §5): its kind with the kind's own named parameters
//! ([`FaultSpec`]), and when and whom it hits ([`Fault`], one `[[fault]]` entry of a scenario,
//! one `encircle inject`, one fault a campaign draws).
//!
//! The wire carries a fault as a [`FaultCommand`]: a kind code and four numbers,
//! `params: [f64; 4]` (docs/PROTOCOL.md, include/encircle.h). [`FaultSpec::encode`] and
//! [`FaultSpec::decode`] are the one place that knows which number is which; everything else
//! matches on the variant.

use std::fmt;

use serde::de::{self, DeserializeSeed, MapAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize};

use crate::msg::{fault_source, FaultCommand, FaultKind, NO_UAV, PLANT};

/// What `garbage` writes into the state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum GarbageValue {
    /// x and vy become NaN.
    #[default]
    Nan,
    /// y becomes +∞ and vx −∞.
    Inf,
    /// x becomes ten times the largest position a reader accepts.
    OutOfRange,
}

/// The time profile of a `wind_gust`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum GustProfile {
    /// Full force over [at, at + duration).
    #[default]
    Step,
    /// The "1 − cos" gust: F·(1 − cos(2π t/duration))/2, peaking mid-way.
    OneMinusCos,
}

/// Which UAVs a fault hits: one index, or `"all"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum UavSelect {
    One(usize),
    All(AllUavs),
}

/// The word `"all"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AllUavs {
    All,
}

impl UavSelect {
    /// Every UAV.
    pub const ALL: Self = Self::All(AllUavs::All);

    /// The contract's `uav` field: the index, or [`NO_UAV`] for all.
    pub fn code(self) -> u32 {
        match self {
            Self::One(i) => i as u32,
            Self::All(_) => NO_UAV,
        }
    }
}

/// The longest injected delay + jitter, s: the delay lines hold this much.
pub const MAX_FAULT_DELAY: f64 = 0.25;

/// A fault kind with its parameters: one variant per [`FaultKind`], each with the keys a
/// `[[fault]]` of that kind takes (a key left out is 0, or the enum's default). Serialised with
/// its kind as the `kind` key (`#[serde(tag = "kind")]`), inside a [`Fault`]'s table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum FaultSpec {
    /// The agent of `uav` is SIGKILLed at `at`.
    AgentCrash,
    /// The agent of `uav` stops for `duration`: it reads and sends nothing.
    AgentStall,
    /// The plant discards each setpoint of `uav` with `probability`, 0..=1.
    SetpointDrop { probability: f64 },
    /// The agent of `uav` ignores each state sample with `probability`, 0..=1.
    StateDrop { probability: f64 },
    /// Setpoints of `uav` reach the plant `delay` + uniform [0, `jitter`] s late.
    SetpointDelay { delay: f64, jitter: f64 },
    /// The agent of `uav` reads each state sample `delay` + uniform [0, `jitter`] s late.
    StateDelay { delay: f64, jitter: f64 },
    /// Gaussian noise of σ `sigma` (m) on the position and `sigma_v` (m/s) on the velocity of
    /// the published state.
    SensorNoise { sigma: f64, sigma_v: f64 },
    /// A constant `bias` [x, y] (m) on the published position.
    SensorBias { bias: [f64; 2] },
    /// The published state of `uav` freezes, stamp and all.
    SensorStuck,
    /// The published state of `uav` becomes `value`.
    Garbage { value: GarbageValue },
    /// A force [Fx, Fy] (N) on `uav`, with a time `profile`.
    WindGust {
        force: [f64; 2],
        profile: GustProfile,
    },
    /// The plant is SIGKILLed at `at`.
    PlantCrash,
    /// A link of a deployment carries nothing for the duration, both ways: every host's
    /// (`uav` = all: the plant host's tunnel stops relaying), or that of the host that runs the
    /// agent of `uav` (its tunnel stops).
    LinkCut,
    /// The host that runs the agent of `uav` crashes at `at`: its launcher SIGKILLs itself, and
    /// every process it started dies with it.
    HostCrash,
}

impl FaultSpec {
    /// The kind, as the wire and the record name it.
    pub const fn kind(&self) -> FaultKind {
        match self {
            Self::AgentCrash => FaultKind::AgentCrash,
            Self::AgentStall => FaultKind::AgentStall,
            Self::SetpointDrop { .. } => FaultKind::SetpointDrop,
            Self::StateDrop { .. } => FaultKind::StateDrop,
            Self::SetpointDelay { .. } => FaultKind::SetpointDelay,
            Self::StateDelay { .. } => FaultKind::StateDelay,
            Self::SensorNoise { .. } => FaultKind::SensorNoise,
            Self::SensorBias { .. } => FaultKind::SensorBias,
            Self::SensorStuck => FaultKind::SensorStuck,
            Self::Garbage { .. } => FaultKind::Garbage,
            Self::WindGust { .. } => FaultKind::WindGust,
            Self::PlantCrash => FaultKind::PlantCrash,
            Self::LinkCut => FaultKind::LinkCut,
            Self::HostCrash => FaultKind::HostCrash,
        }
    }

    /// The wire's four numbers (docs/PROTOCOL.md): drops `[probability]`; delays `[delay,
    /// jitter]`; noise `[sigma, sigma_v]`; bias `[x, y]`; garbage `[0 | 1 | 2]` for NaN, ∞, out
    /// of range; gust `[Fx, Fy, 0 | 1]` for step, 1 − cos. Unused numbers are 0.
    pub fn encode(&self) -> [f64; 4] {
        match *self {
            Self::SetpointDrop { probability } | Self::StateDrop { probability } => {
                [probability, 0.0, 0.0, 0.0]
            }
            Self::SetpointDelay { delay, jitter } | Self::StateDelay { delay, jitter } => {
                [delay, jitter, 0.0, 0.0]
            }
            Self::SensorNoise { sigma, sigma_v } => [sigma, sigma_v, 0.0, 0.0],
            Self::SensorBias { bias: [x, y] } => [x, y, 0.0, 0.0],
            Self::Garbage { value } => [
                match value {
                    GarbageValue::Nan => 0.0,
                    GarbageValue::Inf => 1.0,
                    GarbageValue::OutOfRange => 2.0,
                },
                0.0,
                0.0,
                0.0,
            ],
            Self::WindGust {
                force: [fx, fy],
                profile,
            } => [
                fx,
                fy,
                match profile {
                    GustProfile::Step => 0.0,
                    GustProfile::OneMinusCos => 1.0,
                },
                0.0,
            ],
            Self::AgentCrash
            | Self::AgentStall
            | Self::SensorStuck
            | Self::PlantCrash
            | Self::LinkCut
            | Self::HostCrash => [0.0; 4],
        }
    }

    /// The spec of `kind` from the wire's numbers; total, as a bench in another language may
    /// send any: a garbage code is truncated to an integer (0 or below, or NaN: NaN; 1: ∞;
    /// 2 and above: out of range), and a gust profile other than exactly 1 is a step.
    pub fn decode(kind: FaultKind, p: [f64; 4]) -> Self {
        match kind {
            FaultKind::AgentCrash => Self::AgentCrash,
            FaultKind::AgentStall => Self::AgentStall,
            FaultKind::SetpointDrop => Self::SetpointDrop { probability: p[0] },
            FaultKind::StateDrop => Self::StateDrop { probability: p[0] },
            FaultKind::SetpointDelay => Self::SetpointDelay {
                delay: p[0],
                jitter: p[1],
            },
            FaultKind::StateDelay => Self::StateDelay {
                delay: p[0],
                jitter: p[1],
            },
            FaultKind::SensorNoise => Self::SensorNoise {
                sigma: p[0],
                sigma_v: p[1],
            },
            FaultKind::SensorBias => Self::SensorBias { bias: [p[0], p[1]] },
            FaultKind::SensorStuck => Self::SensorStuck,
            FaultKind::Garbage => Self::Garbage {
                value: match p[0] as u32 {
                    0 => GarbageValue::Nan,
                    1 => GarbageValue::Inf,
                    _ => GarbageValue::OutOfRange,
                },
            },
            FaultKind::WindGust => Self::WindGust {
                force: [p[0], p[1]],
                profile: if p[2] == 1.0 {
                    GustProfile::OneMinusCos
                } else {
                    GustProfile::Step
                },
            },
            FaultKind::PlantCrash => Self::PlantCrash,
            FaultKind::LinkCut => Self::LinkCut,
            FaultKind::HostCrash => Self::HostCrash,
        }
    }

    /// The spec of `kind` with the parameters of `given` (a parameter left out is 0, or its
    /// enum's default). Keys the kind does not take are not read; [`Key::is_taken_by`] refuses
    /// them before.
    fn of(kind: FaultKind, g: &Given) -> Self {
        let num = |v: Option<f64>| v.unwrap_or(0.0);
        let pair = |v: Option<[f64; 2]>| v.unwrap_or_default();
        match kind {
            FaultKind::SetpointDrop => Self::SetpointDrop {
                probability: num(g.probability),
            },
            FaultKind::StateDrop => Self::StateDrop {
                probability: num(g.probability),
            },
            FaultKind::SetpointDelay => Self::SetpointDelay {
                delay: num(g.delay),
                jitter: num(g.jitter),
            },
            FaultKind::StateDelay => Self::StateDelay {
                delay: num(g.delay),
                jitter: num(g.jitter),
            },
            FaultKind::SensorNoise => Self::SensorNoise {
                sigma: num(g.sigma),
                sigma_v: num(g.sigma_v),
            },
            FaultKind::SensorBias => Self::SensorBias { bias: pair(g.bias) },
            FaultKind::Garbage => Self::Garbage {
                value: g.value.unwrap_or_default(),
            },
            FaultKind::WindGust => Self::WindGust {
                force: pair(g.force),
                profile: g.profile.unwrap_or_default(),
            },
            FaultKind::AgentCrash
            | FaultKind::AgentStall
            | FaultKind::SensorStuck
            | FaultKind::PlantCrash
            | FaultKind::LinkCut
            | FaultKind::HostCrash => Self::decode(kind, [0.0; 4]),
        }
    }
}

/// The parameter keys a `[[fault]]` of `kind` takes, besides the keys of every kind (`at`,
/// `duration`, `uav`, `kind`, `seed`): the names of its [`FaultSpec`] variant's fields.
pub const fn params_of(kind: FaultKind) -> &'static [&'static str] {
    match kind {
        FaultKind::SetpointDrop | FaultKind::StateDrop => &["probability"],
        FaultKind::SetpointDelay | FaultKind::StateDelay => &["delay", "jitter"],
        FaultKind::SensorNoise => &["sigma", "sigma_v"],
        FaultKind::SensorBias => &["bias"],
        FaultKind::Garbage => &["value"],
        FaultKind::WindGust => &["force", "profile"],
        FaultKind::AgentCrash
        | FaultKind::AgentStall
        | FaultKind::SensorStuck
        | FaultKind::PlantCrash
        | FaultKind::LinkCut
        | FaultKind::HostCrash => &[],
    }
}

/// One fault: when (`at`, `duration`, sim s), whom (`uav`), what ([`FaultSpec`], with its
/// `kind`), and the seed of its random draws. A `[[fault]]` table is one; a key its kind does
/// not take is an error that names the key and the kind.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Fault {
    /// Sim time of the start, s.
    pub at: f64,
    /// How long it lasts, s (0 for a crash: it lasts until a restart). Default 0.
    pub duration: f64,
    /// The UAV, or `"all"` (the default). Not used by `plant_crash`.
    pub uav: UavSelect,
    /// The kind and its parameters.
    #[serde(flatten)]
    pub spec: FaultSpec,
    /// Seed of the fault's random draws. Default 1.
    pub seed: u64,
}

impl Fault {
    /// A fault of `spec` at `at` for `duration` on `uav`, with seed 1.
    pub fn new(at: f64, duration: f64, uav: UavSelect, spec: FaultSpec) -> Self {
        Self {
            at,
            duration,
            uav,
            spec,
            seed: 1,
        }
    }

    pub const fn kind(&self) -> FaultKind {
        self.spec.kind()
    }

    /// The fault as the `fault` service carries it (a timeline's: source
    /// [`fault_source::TIMELINE`]).
    pub fn command(&self) -> FaultCommand {
        FaultCommand {
            kind: self.kind().code(),
            uav: if self.kind() == FaultKind::PlantCrash {
                PLANT
            } else {
                self.uav.code()
            },
            at_ns: (self.at * 1e9).round() as u64,
            duration_ns: (self.duration * 1e9).round() as u64,
            seed: self.seed,
            params: self.spec.encode(),
            source: fault_source::TIMELINE,
            _reserved: 0,
            sent_ns: 0,
        }
    }
}

/// The keys of a `[[fault]]` table, in the order the format lists them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(field_identifier, rename_all = "snake_case")]
enum Key {
    At,
    Duration,
    Uav,
    Kind,
    Probability,
    Delay,
    Jitter,
    Sigma,
    SigmaV,
    Bias,
    Value,
    Force,
    Profile,
    Seed,
}

/// Every key, for serde's "expected one of".
const KEYS: &[&str] = &[
    "at",
    "duration",
    "uav",
    "kind",
    "probability",
    "delay",
    "jitter",
    "sigma",
    "sigma_v",
    "bias",
    "value",
    "force",
    "profile",
    "seed",
];

impl Key {
    fn name(self) -> &'static str {
        KEYS[self as usize]
    }

    /// Whether a fault of `kind` takes this key: every kind takes the keys of when and whom.
    fn is_taken_by(self, kind: FaultKind) -> bool {
        matches!(
            self,
            Self::At | Self::Duration | Self::Uav | Self::Kind | Self::Seed
        ) || params_of(kind).contains(&self.name())
    }
}

/// The error for `key` in a fault of `kind`, which does not take it.
fn not_taken(key: Key, kind: FaultKind) -> String {
    let params = params_of(kind);
    let takes = if params.is_empty() {
        "no parameters".to_string()
    } else {
        params.join(", ")
    };
    format!(
        "unknown field `{}` for kind \"{}\": it takes {takes} (and at, duration, uav, seed)",
        key.name(),
        kind.name()
    )
}

/// The keys of one table as they come, before the kind is known.
#[derive(Default)]
struct Given {
    at: Option<f64>,
    duration: Option<f64>,
    uav: Option<UavSelect>,
    kind: Option<FaultKind>,
    probability: Option<f64>,
    delay: Option<f64>,
    jitter: Option<f64>,
    sigma: Option<f64>,
    sigma_v: Option<f64>,
    bias: Option<[f64; 2]>,
    value: Option<GarbageValue>,
    force: Option<[f64; 2]>,
    profile: Option<GustProfile>,
    seed: Option<u64>,
    /// The parameter keys given, in order.
    params: Vec<Key>,
}

impl Given {
    /// Reads the value of `key` from `map`.
    fn read<'de, A: MapAccess<'de>>(&mut self, key: Key, map: &mut A) -> Result<(), A::Error> {
        fn put<'de, T: Deserialize<'de>, A: MapAccess<'de>>(
            slot: &mut Option<T>,
            key: Key,
            map: &mut A,
        ) -> Result<(), A::Error> {
            if slot.is_some() {
                return Err(de::Error::duplicate_field(key.name()));
            }
            *slot = Some(map.next_value()?);
            Ok(())
        }
        if !matches!(
            key,
            Key::At | Key::Duration | Key::Uav | Key::Kind | Key::Seed
        ) {
            self.params.push(key);
        }
        match key {
            Key::At => put(&mut self.at, key, map),
            Key::Duration => put(&mut self.duration, key, map),
            Key::Uav => put(&mut self.uav, key, map),
            Key::Kind => put(&mut self.kind, key, map),
            Key::Probability => put(&mut self.probability, key, map),
            Key::Delay => put(&mut self.delay, key, map),
            Key::Jitter => put(&mut self.jitter, key, map),
            Key::Sigma => put(&mut self.sigma, key, map),
            Key::SigmaV => put(&mut self.sigma_v, key, map),
            Key::Bias => put(&mut self.bias, key, map),
            Key::Value => put(&mut self.value, key, map),
            Key::Force => put(&mut self.force, key, map),
            Key::Profile => put(&mut self.profile, key, map),
            Key::Seed => put(&mut self.seed, key, map),
        }
    }

    fn into_fault<E: de::Error>(self) -> Result<Fault, E> {
        let kind = self.kind.ok_or_else(|| E::missing_field("kind"))?;
        let at = self.at.ok_or_else(|| E::missing_field("at"))?;
        if let Some(&key) = self.params.iter().find(|k| !k.is_taken_by(kind)) {
            return Err(E::custom(not_taken(key, kind)));
        }
        Ok(Fault {
            at,
            duration: self.duration.unwrap_or(0.0),
            uav: self.uav.unwrap_or(UavSelect::ALL),
            spec: FaultSpec::of(kind, &self),
            seed: self.seed.unwrap_or(1),
        })
    }
}

/// A key of a table whose kind may be known already: a key that kind does not take is refused
/// here, so that the error carries the key's position (a TOML reader's line). A key before
/// `kind` is checked once the table is read, where the error has the table's position.
struct KeyOf(Option<FaultKind>);

impl<'de> DeserializeSeed<'de> for KeyOf {
    type Value = Key;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<Key, D::Error> {
        let key = Key::deserialize(d)?;
        match self.0 {
            Some(kind) if !key.is_taken_by(kind) => Err(de::Error::custom(not_taken(key, kind))),
            _ => Ok(key),
        }
    }
}

struct FaultVisitor;

impl<'de> Visitor<'de> for FaultVisitor {
    type Value = Fault;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a fault table (at, kind, and the kind's keys)")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Fault, A::Error> {
        let mut given = Given::default();
        while let Some(key) = map.next_key_seed(KeyOf(given.kind))? {
            given.read(key, &mut map)?;
        }
        given.into_fault()
    }
}

/// Read key by key (not through serde's derive for an internally tagged enum, which buffers the
/// table first and so loses each value's position): a wrong type or an unknown kind is an error
/// at its value's line, an unknown key at its key's.
impl<'de> Deserialize<'de> for Fault {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_struct("Fault", KEYS, FaultVisitor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One spec of every kind, with parameters that differ from each other and from 0.
    pub(crate) fn one_of_each() -> Vec<FaultSpec> {
        let specs = vec![
            FaultSpec::AgentCrash,
            FaultSpec::AgentStall,
            FaultSpec::SetpointDrop { probability: 0.25 },
            FaultSpec::StateDrop { probability: 0.75 },
            FaultSpec::SetpointDelay {
                delay: 0.05,
                jitter: 0.02,
            },
            FaultSpec::StateDelay {
                delay: 0.1,
                jitter: 0.03,
            },
            FaultSpec::SensorNoise {
                sigma: 0.01,
                sigma_v: 0.02,
            },
            FaultSpec::SensorBias { bias: [0.1, -0.2] },
            FaultSpec::SensorStuck,
            FaultSpec::Garbage {
                value: GarbageValue::OutOfRange,
            },
            FaultSpec::WindGust {
                force: [-2.0, 1.5],
                profile: GustProfile::OneMinusCos,
            },
            FaultSpec::PlantCrash,
            FaultSpec::LinkCut,
            FaultSpec::HostCrash,
        ];
        let kinds: Vec<FaultKind> = specs.iter().map(FaultSpec::kind).collect();
        assert_eq!(
            kinds,
            FaultKind::ALL,
            "one spec of every kind, in wire order"
        );
        specs
    }

    #[test]
    fn every_kind_survives_the_wire() {
        for spec in one_of_each() {
            assert_eq!(FaultSpec::decode(spec.kind(), spec.encode()), spec);
        }
        for value in [
            GarbageValue::Nan,
            GarbageValue::Inf,
            GarbageValue::OutOfRange,
        ] {
            let g = FaultSpec::Garbage { value };
            assert_eq!(FaultSpec::decode(FaultKind::Garbage, g.encode()), g);
        }
        let step = FaultSpec::WindGust {
            force: [1.0, 0.0],
            profile: GustProfile::Step,
        };
        assert_eq!(FaultSpec::decode(FaultKind::WindGust, step.encode()), step);
        // The wire's layout, as docs/PROTOCOL.md gives it.
        let gust = one_of_each()[10];
        assert_eq!(gust.encode(), [-2.0, 1.5, 1.0, 0.0]);
        assert_eq!(one_of_each()[3].encode(), [0.75, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn any_wire_numbers_decode() {
        let garbage = |x: f64| FaultSpec::decode(FaultKind::Garbage, [x, 0.0, 0.0, 0.0]);
        let value = |s: FaultSpec| match s {
            FaultSpec::Garbage { value } => value,
            other => panic!("{other:?}"),
        };
        assert_eq!(value(garbage(f64::NAN)), GarbageValue::Nan);
        assert_eq!(value(garbage(-3.0)), GarbageValue::Nan);
        assert_eq!(value(garbage(1.9)), GarbageValue::Inf);
        assert_eq!(value(garbage(7.0)), GarbageValue::OutOfRange);
        let gust = FaultSpec::decode(FaultKind::WindGust, [1.0, 2.0, 0.5, 9.0]);
        assert_eq!(
            gust,
            FaultSpec::WindGust {
                force: [1.0, 2.0],
                profile: GustProfile::Step
            }
        );
    }

    fn load(text: &str) -> Result<Fault, String> {
        #[derive(Deserialize)]
        struct File {
            fault: Vec<Fault>,
        }
        toml_edit::de::from_str::<File>(text)
            .map(|f| f.fault[0])
            .map_err(|e| e.to_string())
    }

    #[test]
    fn a_table_of_every_kind_round_trips_with_exactly_its_keys() {
        for spec in one_of_each() {
            let f = Fault {
                seed: 7,
                ..Fault::new(1.5, 2.0, UavSelect::One(1), spec)
            };
            #[derive(Serialize)]
            struct File {
                fault: Vec<Fault>,
            }
            // As a resolved scenario writes it.
            let text = toml_edit::ser::to_string_pretty(&File { fault: vec![f] }).unwrap();
            assert_eq!(load(&text), Ok(f), "{text}");
            let doc: toml_edit::DocumentMut = text.parse().unwrap();
            let keys: Vec<String> = match &doc["fault"] {
                toml_edit::Item::ArrayOfTables(a) => a
                    .get(0)
                    .unwrap()
                    .iter()
                    .map(|(k, _)| k.to_string())
                    .collect(),
                other => panic!("not an array of tables: {other:?}"),
            };
            let mut want = vec!["at", "duration", "uav", "kind"];
            want.extend(params_of(spec.kind()));
            want.push("seed");
            assert_eq!(keys, want, "{text}");
        }
    }

    #[test]
    fn a_key_the_kind_does_not_take_is_an_error_naming_both() {
        // After the kind: refused at the key.
        let e = load("[[fault]]\nat = 1.0\nkind = \"sensor_bias\"\nsigma = 0.1\n").unwrap_err();
        assert!(e.contains("line 4"), "{e}");
        assert!(e.contains("`sigma`") && e.contains("sensor_bias"), "{e}");
        assert!(e.contains("it takes bias"), "{e}");
        // Before it: refused once the table is read.
        let e =
            load("[[fault]]\nat = 1.0\nprobability = 0.5\nkind = \"agent_crash\"\n").unwrap_err();
        assert!(
            e.contains("`probability`") && e.contains("agent_crash"),
            "{e}"
        );
        assert!(e.contains("no parameters"), "{e}");
        // Left out: 0, or the default.
        let f = load("[[fault]]\nat = 1.0\nkind = \"wind_gust\"\nforce = [1, 2]\n").unwrap();
        assert_eq!(
            (f.spec, f.duration, f.uav, f.seed),
            (
                FaultSpec::WindGust {
                    force: [1.0, 2.0],
                    profile: GustProfile::Step
                },
                0.0,
                UavSelect::ALL,
                1
            )
        );
        // No kind, no start, a key of no kind.
        assert!(load("[[fault]]\nat = 1.0\n")
            .unwrap_err()
            .contains("`kind`"));
        let e = load("[[fault]]\nkind = \"sensor_stuck\"\n").unwrap_err();
        assert!(e.contains("`at`"), "{e}");
        let e = load("[[fault]]\nat = 1.0\nkind = \"garbage\"\nsize = 3\n").unwrap_err();
        assert!(
            e.contains("unknown field `size`") && e.contains("line 4"),
            "{e}"
        );
    }
}
