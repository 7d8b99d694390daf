//! Faults (docs/ARCHITECTURE.md §5): what one is ([`FaultSpec`] and [`Fault`], with the one
//! encoding to the wire and the one check, in `spec.rs` and `validate.rs`), and the faults in
//! force in a process, shared by the plant and the agents.
//!
//! A [`FaultSet`] holds the scenario's timeline and the live injections from the `fault` service,
//! each with its own seeded random stream, so that a lockstep run with the same seeds draws the
//! same drops, jitter and noise. It holds at most [`MAX_FAULTS`] entries, allocated once; a full
//! set refuses more ([`FaultSet::push`] returns `false`).

mod spec;
mod validate;

pub use spec::{
    params_of, AllUavs, Fault, FaultSpec, GarbageValue, GustProfile, UavSelect, MAX_FAULT_DELAY,
};

use crate::msg::{FaultCommand, FaultKind, NO_UAV};

/// Faults one process keeps: its timeline plus live injections.
pub const MAX_FAULTS: usize = 64;

/// A small seeded generator (SplitMix64): fast, allocation-free and reproducible.
#[derive(Debug, Clone, Copy)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed ^ 0x9e37_79b9_7f4a_7c15)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(f64::MIN_POSITIVE);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// One fault and its random stream.
#[derive(Debug, Clone, Copy)]
pub struct Active {
    /// `cmd.kind` and `cmd.params`, decoded.
    pub spec: FaultSpec,
    pub cmd: FaultCommand,
    pub rng: Rng,
}

impl Active {
    pub fn kind(&self) -> FaultKind {
        self.spec.kind()
    }
    /// Whether the fault hits `uav`.
    pub fn hits(&self, uav: usize) -> bool {
        self.cmd.uav == NO_UAV || self.cmd.uav as usize == uav
    }
    /// Whether sim time `t_ns` is within [at, at + duration).
    pub fn is_on(&self, t_ns: u64) -> bool {
        t_ns >= self.cmd.at_ns && t_ns - self.cmd.at_ns < self.cmd.duration_ns
    }
    /// A random stream of its own for the draw keyed by (`uav`, `key`), derived from the fault's
    /// seed and not advancing its stream: the value does not depend on the order in which the
    /// draws of different UAVs come. The plant draws a setpoint's drop and delay this way,
    /// keyed by the setpoint's state tick and sequence number, because setpoints of different
    /// agents arrive in an order no run controls, and a stream shared by `uav = "all"` drawn in
    /// arrival order made two lockstep runs of one scenario drop different setpoints.
    pub fn keyed(&self, uav: usize, key: u64) -> Rng {
        let mut base = self.rng;
        let salt = base.next_u64() ^ (uav as u64).wrapping_mul(0xd1b5_4a32_d192_ed03);
        let mut mixed = Rng::new(salt ^ key.wrapping_mul(0x8cb9_2ba7_2f3d_8dd7));
        Rng::new(mixed.next_u64())
    }
    /// The fault's time profile at `t_ns` (1 for a step; the 1 − cos shape for a gust of that
    /// profile).
    pub fn profile(&self, t_ns: u64) -> f64 {
        if let FaultSpec::WindGust {
            profile: GustProfile::OneMinusCos,
            ..
        } = self.spec
        {
            let s = (t_ns - self.cmd.at_ns) as f64 / self.cmd.duration_ns.max(1) as f64;
            0.5 * (1.0 - (std::f64::consts::TAU * s).cos())
        } else {
            1.0
        }
    }
}

/// The faults one process applies.
#[derive(Debug, Clone)]
pub struct FaultSet {
    faults: Vec<Active>,
}

impl FaultSet {
    /// The set for a scenario's timeline; room for [`MAX_FAULTS`] in all.
    pub fn new(timeline: &[Fault]) -> Self {
        let mut set = Self {
            faults: Vec::with_capacity(MAX_FAULTS),
        };
        for f in timeline {
            set.push(f.command());
        }
        set
    }

    /// Adds a fault. Returns `false` (and drops it) when the set is full or the kind is unknown.
    pub fn push(&mut self, cmd: FaultCommand) -> bool {
        let Ok(kind) = cmd.fault_kind() else {
            return false;
        };
        if self.faults.len() == MAX_FAULTS {
            return false;
        }
        // Distinct streams for equal seeds of different faults.
        let salt = (self.faults.len() as u64) << 32 | u64::from(cmd.kind);
        self.faults.push(Active {
            spec: FaultSpec::decode(kind, cmd.params),
            cmd,
            rng: Rng::new(cmd.seed ^ salt.wrapping_mul(0x2545_f491_4f6c_dd1d)),
        });
        true
    }

    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// Whether any fault of `kind` is on for `uav` at `t_ns`.
    pub fn any_on(&self, kind: FaultKind, uav: usize, t_ns: u64) -> bool {
        self.faults
            .iter()
            .any(|a| a.kind() == kind && a.hits(uav) && a.is_on(t_ns))
    }

    /// Every fault that is on for `uav` at `t_ns`, in the order they came; a caller matches on
    /// [`Active::spec`] for the kinds it applies.
    pub fn on(&mut self, uav: usize, t_ns: u64) -> impl Iterator<Item = &mut Active> {
        self.faults
            .iter_mut()
            .filter(move |a| a.hits(uav) && a.is_on(t_ns))
    }

    /// A fault of `kind` for `uav` whose start lies in (prev_ns, t_ns]: a one-shot event such as
    /// a crash, which fires once, and never for a process that started after it.
    pub fn crossed(&self, kind: FaultKind, uav: usize, prev_ns: u64, t_ns: u64) -> Option<&Active> {
        self.faults.iter().find(|a| {
            a.kind() == kind && a.hits(uav) && prev_ns < a.cmd.at_ns && a.cmd.at_ns <= t_ns
        })
    }

    /// Whether any fault hits the process at all (the plant skips its fault pass when not).
    pub fn has_kind(&self, kind: FaultKind) -> bool {
        self.faults.iter().any(|a| a.kind() == kind)
    }
}

/// Ends the calling process with SIGKILL, as `kill -9` would: no destructor, no clean-up. The
/// `agent_crash` and `plant_crash` faults of a timeline use it.
pub fn kill_self() -> ! {
    // SAFETY: kill and getpid take plain integers.
    unsafe {
        libc::kill(libc::getpid(), libc::SIGKILL);
    }
    // SIGKILL cannot be caught; this is not reached.
    std::process::abort()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_keyed_draw_does_not_depend_on_the_order_of_draws() {
        let text =
            "[[fault]]\nat = 1.0\nduration = 0.5\nkind = \"setpoint_drop\"\nprobability = 0.5\n";
        let s = crate::scenario::ScenarioSource::from_str("t", text)
            .unwrap()
            .load()
            .unwrap();
        let set = FaultSet::new(&s.fault);
        let a = set.faults[0];
        let draw = |uav, key| a.keyed(uav, key).uniform();
        // The same key gives the same value, whatever was drawn before; other keys differ.
        let first = draw(1, 7);
        let _ = (draw(0, 7), draw(2, 7), draw(1, 8));
        assert_eq!(draw(1, 7).to_bits(), first.to_bits());
        assert_ne!(draw(0, 7), first);
        assert_ne!(draw(1, 8), first);
        // Keyed draws still look uniform.
        let xs: Vec<f64> = (0..10_000).map(|k| draw(k % 3, k as u64 / 3)).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        assert!((mean - 0.5).abs() < 0.02, "mean {mean}");
        assert!(xs.iter().all(|x| (0.0..1.0).contains(x)));
    }
    use crate::scenario::ScenarioSource;

    #[test]
    fn timeline_faults_are_on_over_their_window_and_hit_their_uav() {
        let text = "[[fault]]\nat = 1.0\nduration = 0.5\nuav = 1\nkind = \"setpoint_drop\"\nprobability = 0.5\n\
                    [[fault]]\nat = 2.0\nuav = 2\nkind = \"agent_crash\"\n";
        let s = ScenarioSource::from_str("f", text).unwrap().load().unwrap();
        let set = FaultSet::new(&s.fault);
        let ms = 1_000_000;
        assert!(!set.any_on(FaultKind::SetpointDrop, 1, 999 * ms));
        assert!(set.any_on(FaultKind::SetpointDrop, 1, 1000 * ms));
        assert!(set.any_on(FaultKind::SetpointDrop, 1, 1499 * ms));
        assert!(!set.any_on(FaultKind::SetpointDrop, 1, 1500 * ms));
        assert!(!set.any_on(FaultKind::SetpointDrop, 0, 1200 * ms));
        assert!(set
            .crossed(FaultKind::AgentCrash, 2, 1990 * ms, 2000 * ms)
            .is_some());
        assert!(set
            .crossed(FaultKind::AgentCrash, 2, 2000 * ms, 2010 * ms)
            .is_none());
        assert!(set
            .crossed(FaultKind::AgentCrash, 1, 1990 * ms, 2000 * ms)
            .is_none());
    }

    #[test]
    fn random_streams_are_reproducible_and_uniform() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        let xs: Vec<f64> = (0..10_000).map(|_| a.uniform()).collect();
        assert!(xs
            .iter()
            .zip((0..).map(|_| b.uniform()))
            .all(|(x, y)| *x == y));
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        assert!((mean - 0.5).abs() < 0.02, "{mean}");
        let mut c = Rng::new(3);
        let ns: Vec<f64> = (0..10_000).map(|_| c.normal()).collect();
        let m = ns.iter().sum::<f64>() / ns.len() as f64;
        let v = ns.iter().map(|x| (x - m).powi(2)).sum::<f64>() / ns.len() as f64;
        assert!(m.abs() < 0.05 && (v - 1.0).abs() < 0.05, "{m} {v}");
    }

    #[test]
    fn a_full_set_and_an_unknown_kind_are_refused() {
        let mut set = FaultSet::new(&[]);
        let cmd = FaultCommand {
            kind: FaultKind::SensorNoise.code(),
            ..Default::default()
        };
        for _ in 0..MAX_FAULTS {
            assert!(set.push(cmd));
        }
        assert!(!set.push(cmd));
        let unknown = FaultCommand {
            kind: 100,
            ..Default::default()
        };
        assert!(!FaultSet::new(&[]).push(unknown));
    }

    #[test]
    fn fault_kinds_keep_their_wire_values_and_names() {
        use crate::msg::UnknownKind;
        for (i, k) in FaultKind::ALL.into_iter().enumerate() {
            assert_eq!(k.code(), i as u32 + 1);
            assert_eq!(FaultKind::try_from(k.code()), Ok(k));
            // The scenario's spelling is the record's.
            let json = serde_json::to_value(k).unwrap();
            assert_eq!(json.as_str(), Some(k.name()));
        }
        assert_eq!(
            (FaultKind::WindGust.code(), FaultKind::LinkCut.code()),
            (11, 13)
        );
        let bad = FaultKind::try_from(42).unwrap_err();
        assert_eq!(
            bad,
            UnknownKind {
                what: "fault",
                value: 42
            }
        );
        assert!(bad.to_string().contains("42"), "{bad}");
        assert!(FaultKind::try_from(0).is_err());
    }

    #[test]
    fn lifecycle_events_survive_the_wire() {
        use crate::msg::{Lifecycle, LifecycleEvent, ProcessEnd, PLANT};
        let events = [
            Lifecycle::ProcessExit {
                uav: PLANT,
                pid: 42,
                end: ProcessEnd::Signal(9),
            },
            Lifecycle::ProcessExit {
                uav: 1,
                pid: 7,
                end: ProcessEnd::Exit(3),
            },
            Lifecycle::ProcessRestart {
                uav: NO_UAV,
                pid: 8,
            },
            Lifecycle::LinkDown {
                uav: NO_UAV,
                at_ns: 20_000_000_000,
                duration_ns: 1_000_000_000,
            },
            Lifecycle::LinkUp {
                uav: 2,
                at_ns: 21_000_000_000,
                duration_ns: 1_000_000_000,
            },
            Lifecycle::SideReady {
                uav: 1,
                far_agents: 2,
            },
            Lifecycle::PeerRefused { uav: NO_UAV },
        ];
        for e in events {
            assert_eq!(Lifecycle::try_from(&e.event()), Ok(e));
        }
        let exit = events[0].event();
        assert_eq!(
            (exit.uav, exit.pid, exit.signal, exit.exit_code),
            (PLANT, 42, 9, 0)
        );
        let bad = LifecycleEvent {
            kind: 99,
            ..Default::default()
        };
        let err = Lifecycle::try_from(&bad).unwrap_err();
        assert!(err.to_string().contains("99"), "{err}");
    }
}
