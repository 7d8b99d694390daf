//! A campaign's `[[draw]]` entries and the faults they draw: a pure function of the entries,
//! the swarm size and the seed, through the seeded generator the faults themselves use
//! ([`encircle_runtime::fault::Rng`]). docs/ARCHITECTURE.md §6.2.

use serde::Deserialize;

use encircle_runtime::fault::Rng;
use encircle_runtime::scenario::{
    AllUavs, Fault, FaultKind, FaultSpec, UavSelect, MAX_FAULT_DELAY,
};

/// `[min, max]`, both included.
pub type Span = [f64; 2];

/// `kind`: one fault kind, or a list to pick from.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum Kinds {
    One(FaultKind),
    Many(Vec<FaultKind>),
}

impl Kinds {
    pub fn list(&self) -> &[FaultKind] {
        match self {
            Self::One(k) => std::slice::from_ref(k),
            Self::Many(v) => v,
        }
    }
}

/// `uav`: `"any"` (one UAV, drawn), `"all"`, or a list to pick one from.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum UavPick {
    Word(UavWord),
    List(Vec<usize>),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UavWord {
    Any,
    All,
}

fn any_uav() -> UavPick {
    UavPick::Word(UavWord::Any)
}

fn one_each() -> [u32; 2] {
    [1, 1]
}

/// One `[[draw]]` entry: `count` faults per run, each of a kind picked from `kind`, with its
/// times and parameters uniform in the given spans.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Draw {
    pub kind: Kinds,
    #[serde(default = "any_uav")]
    pub uav: UavPick,
    /// Onset, sim s.
    pub at: Span,
    /// s; needed by every kind but `agent_crash`.
    #[serde(default)]
    pub duration: Option<Span>,
    /// How many faults of this entry per run.
    #[serde(default = "one_each")]
    pub count: [u32; 2],
    #[serde(default)]
    pub probability: Option<Span>,
    #[serde(default)]
    pub delay: Option<Span>,
    #[serde(default)]
    pub jitter: Option<Span>,
    #[serde(default)]
    pub sigma: Option<Span>,
    #[serde(default)]
    pub sigma_v: Option<Span>,
    /// Each axis of the position bias, m.
    #[serde(default)]
    pub bias: Option<Span>,
    /// Each axis of the gust's force, N.
    #[serde(default)]
    pub force: Option<Span>,
}

/// Most faults one entry may draw per run.
pub const MAX_COUNT: u32 = 16;

/// Why an entry cannot draw valid faults: the key (`draw[i].at`) and what is wrong. `n` is the
/// swarm size, `duration` the run's.
pub fn validate(i: usize, d: &Draw, n: usize, duration: f64) -> Result<(), (String, String)> {
    let key = |k: &str| format!("draw[{i}].{k}");
    let kinds = d.kind.list();
    if kinds.is_empty() {
        return Err((key("kind"), "is empty: name at least one fault kind".into()));
    }
    for k in kinds {
        let why = match k {
            FaultKind::LinkCut => {
                "needs a link (deploy.far_agents), which a campaign does not set up"
            }
            FaultKind::PlantCrash => "needs a realtime run; campaign runs are lockstep",
            _ => continue,
        };
        return Err((key("kind"), format!("\"{}\" {why}", k.name())));
    }
    span(&key("at"), d.at, 0.0, duration - 1e-9)?;
    let [lo, hi] = d.count;
    if lo > hi || hi > MAX_COUNT {
        return Err((
            key("count"),
            format!("= [{lo}, {hi}]: allowed min ≤ max ≤ {MAX_COUNT}"),
        ));
    }
    validate_uav(&key("uav"), &d.uav, kinds, n)?;
    let timed = kinds.iter().any(|k| *k != FaultKind::AgentCrash);
    need(
        d.duration,
        timed,
        &key("duration"),
        "every kind but agent_crash",
    )?;
    if let Some(s) = d.duration {
        span(&key("duration"), s, 1e-3, f64::INFINITY)?;
    }
    validate_params(d, kinds, &key)
}

fn validate_uav(
    key: &str,
    pick: &UavPick,
    kinds: &[FaultKind],
    n: usize,
) -> Result<(), (String, String)> {
    match pick {
        UavPick::List(l) if l.is_empty() => Err((key.into(), "is empty".into())),
        UavPick::List(l) => match l.iter().find(|&&u| u >= n) {
            Some(u) => Err((
                key.into(),
                format!("names UAV {u}, which does not exist: allowed 0..{n}"),
            )),
            None => Ok(()),
        },
        UavPick::Word(UavWord::All)
            if kinds
                .iter()
                .any(|k| matches!(k, FaultKind::AgentCrash | FaultKind::AgentStall)) =>
        {
            Err((
                key.into(),
                "= \"all\": agent_crash and agent_stall need one UAV (\"any\" or a list)".into(),
            ))
        }
        UavPick::Word(_) => Ok(()),
    }
}

fn validate_params(
    d: &Draw,
    kinds: &[FaultKind],
    key: &impl Fn(&str) -> String,
) -> Result<(), (String, String)> {
    use FaultKind as K;
    let uses = |set: &[FaultKind]| kinds.iter().any(|k| set.contains(k));
    let drops = uses(&[K::SetpointDrop, K::StateDrop]);
    let delays = uses(&[K::SetpointDelay, K::StateDelay]);
    need(d.probability, drops, &key("probability"), "the drops")?;
    need(d.delay, delays, &key("delay"), "the delays")?;
    need(
        d.sigma,
        uses(&[K::SensorNoise]),
        &key("sigma"),
        "sensor_noise",
    )?;
    need(d.bias, uses(&[K::SensorBias]), &key("bias"), "sensor_bias")?;
    need(d.force, uses(&[K::WindGust]), &key("force"), "wind_gust")?;
    if let Some(s) = d.probability {
        span(&key("probability"), s, 0.0, 1.0)?;
    }
    for (k, s) in [("delay", d.delay), ("jitter", d.jitter)] {
        if let Some(s) = s {
            span(&key(k), s, 0.0, MAX_FAULT_DELAY)?;
        }
    }
    let longest = d.delay.map_or(0.0, |s| s[1]) + d.jitter.map_or(0.0, |s| s[1]);
    if longest > MAX_FAULT_DELAY {
        return Err((
            key("delay"),
            format!("max + jitter max = {longest} s: allowed ≤ {MAX_FAULT_DELAY} s"),
        ));
    }
    for (k, s) in [("sigma", d.sigma), ("sigma_v", d.sigma_v)] {
        if let Some(s) = s {
            span(&key(k), s, 0.0, f64::INFINITY)?;
        }
    }
    for (k, s) in [("bias", d.bias), ("force", d.force)] {
        if let Some(s) = s {
            span(&key(k), s, f64::NEG_INFINITY, f64::INFINITY)?;
        }
    }
    Ok(())
}

fn need(s: Option<Span>, needed: bool, key: &str, who: &str) -> Result<(), (String, String)> {
    if needed && s.is_none() {
        return Err((key.into(), format!("is missing: {who} need a [min, max]")));
    }
    Ok(())
}

/// `[min, max]` with lo ≤ min ≤ max ≤ hi, both finite.
fn span(key: &str, s: Span, lo: f64, hi: f64) -> Result<(), (String, String)> {
    let [a, b] = s;
    if a.is_finite() && b.is_finite() && lo <= a && a <= b && b <= hi {
        return Ok(());
    }
    let hi = if hi.is_finite() {
        format!("{hi:.3}")
    } else {
        "∞".into()
    };
    let lo = if lo.is_finite() {
        format!("{lo}")
    } else {
        "-∞".into()
    };
    Err((
        key.into(),
        format!("= [{a}, {b}]: allowed {lo} ≤ min ≤ max ≤ {hi}"),
    ))
}

/// The faults of one run: for each entry in order, its `count` faults, drawn from the entry's
/// own stream of `seed` (so adding an entry leaves the others' draws alone), then sorted by
/// onset. Same entries, `n` and seed: the same faults.
pub fn draw(draws: &[Draw], n: usize, seed: u64) -> Vec<Fault> {
    let mut out = Vec::new();
    for (i, d) in draws.iter().enumerate() {
        let mut rng = stream(seed, i as u64);
        let [lo, hi] = d.count;
        let count = lo + pick(&mut rng, (hi - lo + 1) as usize) as u32;
        for _ in 0..count {
            out.push(one(d, n, &mut rng));
        }
    }
    out.sort_by(|a, b| a.at.total_cmp(&b.at));
    out
}

/// Leaves `quiet` s after each `agent_crash` of `faults` (sorted by onset) in which no other
/// fault starts, so that the crash's recovery is measured to the formation's return
/// (docs/ARCHITECTURE.md §6.2): a fault drawn to start inside that window starts at its end
/// instead, and is left out when that is not before `end` (the run's duration). Faults are
/// taken in onset order, so a moved fault is checked against the crashes after it; the result
/// is sorted by onset.
pub fn keep_quiet(faults: &mut Vec<Fault>, quiet: f64, end: f64) {
    if quiet <= 0.0 {
        return;
    }
    // Latest first, a crash after the other faults of its onset, so that pop takes the earliest.
    let later_first = |a: &Fault, b: &Fault| {
        let key = |f: &Fault| (f.at, f.kind() != FaultKind::AgentCrash);
        let (ka, kb) = (key(a), key(b));
        kb.0.total_cmp(&ka.0).then(kb.1.cmp(&ka.1))
    };
    let mut out: Vec<Fault> = Vec::with_capacity(faults.len());
    let mut pending: Vec<Fault> = std::mem::take(faults);
    pending.sort_by(later_first);
    while let Some(mut f) = pending.pop() {
        let window = out
            .iter()
            .filter(|c| c.kind() == FaultKind::AgentCrash)
            .map(|c| (c.at, c.at + quiet))
            .find(|&(from, to)| from <= f.at && f.at < to);
        if let Some((_, to)) = window {
            // Rounded up to the draws' 1 ms, so that it is out of the window.
            f.at = ((to * 1e3).ceil() / 1e3).max(to);
            if f.at >= end {
                continue;
            }
            // Back in onset order: it may fall inside a later crash's window.
            pending.push(f);
            pending.sort_by(later_first);
            continue;
        }
        out.push(f);
    }
    *faults = out;
}

fn stream(seed: u64, entry: u64) -> Rng {
    let mut mixed = Rng::new(seed ^ (entry + 1).wrapping_mul(0xd6e8_feb8_6659_fd93));
    Rng::new(mixed.next_u64())
}

/// An index in 0..len (len ≥ 1).
fn pick(rng: &mut Rng, len: usize) -> usize {
    ((rng.uniform() * len as f64) as usize).min(len.saturating_sub(1))
}

/// Uniform in the span, rounded to `step` and kept inside it.
fn within(rng: &mut Rng, [a, b]: Span, step: f64) -> f64 {
    let v = a + (b - a) * rng.uniform();
    ((v / step).round() * step).clamp(a, b)
}

fn one(d: &Draw, n: usize, rng: &mut Rng) -> Fault {
    let kinds = d.kind.list();
    let kind = kinds[pick(rng, kinds.len())];
    let uav = match &d.uav {
        UavPick::Word(UavWord::Any) => UavSelect::One(pick(rng, n)),
        UavPick::Word(UavWord::All) => UavSelect::All(AllUavs::All),
        UavPick::List(l) => UavSelect::One(l[pick(rng, l.len())]),
    };
    let at = within(rng, d.at, 1e-3);
    let duration = d.duration.map_or(0.0, |s| within(rng, s, 1e-3));
    // Every range is drawn whatever the kind, so that the stream does not depend on it.
    let mut param = |s: Option<Span>| s.map_or(0.0, |s| within(rng, s, 1e-4));
    let probability = param(d.probability);
    let delay = param(d.delay);
    let jitter = param(d.jitter);
    let sigma = param(d.sigma);
    let sigma_v = param(d.sigma_v);
    let bias = [param(d.bias), param(d.bias)];
    let force = [param(d.force), param(d.force)];
    let spec = match kind {
        FaultKind::SetpointDrop => FaultSpec::SetpointDrop { probability },
        FaultKind::StateDrop => FaultSpec::StateDrop { probability },
        FaultKind::SetpointDelay => FaultSpec::SetpointDelay { delay, jitter },
        FaultKind::StateDelay => FaultSpec::StateDelay { delay, jitter },
        FaultKind::SensorNoise => FaultSpec::SensorNoise { sigma, sigma_v },
        FaultKind::SensorBias => FaultSpec::SensorBias { bias },
        FaultKind::WindGust => FaultSpec::WindGust {
            force,
            profile: Default::default(),
        },
        // Garbage at its default value; the kinds without parameters.
        FaultKind::Garbage
        | FaultKind::AgentCrash
        | FaultKind::AgentStall
        | FaultKind::SensorStuck
        | FaultKind::PlantCrash
        | FaultKind::LinkCut
        | FaultKind::HostCrash => FaultSpec::decode(kind, [0.0; 4]),
    };
    let duration = if kind == FaultKind::AgentCrash {
        0.0
    } else {
        duration
    };
    Fault {
        // TOML integers are signed 64-bit.
        seed: rng.next_u64() >> 33,
        ..Fault::new(at, duration, uav, spec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    trait At {
        fn with_at(self, at: f64) -> Self;
    }

    impl At for Fault {
        fn with_at(mut self, at: f64) -> Self {
            self.at = at;
            self
        }
    }

    fn entry(kinds: Vec<FaultKind>) -> Draw {
        Draw {
            kind: Kinds::Many(kinds),
            uav: any_uav(),
            at: [1.0, 5.0],
            duration: Some([0.5, 2.0]),
            count: [0, 3],
            probability: Some([0.2, 0.8]),
            delay: Some([0.01, 0.1]),
            jitter: Some([0.0, 0.05]),
            sigma: None,
            sigma_v: None,
            bias: None,
            force: None,
        }
    }

    #[test]
    fn the_same_seed_draws_the_same_faults_and_another_seed_others() {
        let draws = vec![
            entry(vec![FaultKind::SetpointDrop, FaultKind::StateDelay]),
            entry(vec![FaultKind::AgentCrash]),
        ];
        let a = draw(&draws, 4, 7);
        assert_eq!(a, draw(&draws, 4, 7));
        let others: Vec<Vec<Fault>> = (8..20).map(|s| draw(&draws, 4, s)).collect();
        assert!(others.iter().any(|o| *o != a));
        // Counts in range, times and parameters in their spans, onsets in order.
        for faults in others.iter().chain([&a]) {
            assert!(faults.len() <= 6);
            assert!(faults.windows(2).all(|w| w[0].at <= w[1].at));
            for f in faults {
                assert!((1.0..=5.0).contains(&f.at), "{f:?}");
                assert!(matches!(f.uav, UavSelect::One(u) if u < 4));
                match f.kind() {
                    FaultKind::AgentCrash => assert_eq!(f.duration, 0.0),
                    _ => assert!((0.5..=2.0).contains(&f.duration), "{f:?}"),
                }
                match f.spec {
                    FaultSpec::SetpointDrop { probability } => {
                        assert!((0.2..=0.8).contains(&probability))
                    }
                    FaultSpec::StateDelay { delay, jitter } => {
                        assert!(delay + jitter <= 0.15 + 1e-12)
                    }
                    FaultSpec::AgentCrash => {}
                    other => panic!("not a kind of the entries: {other:?}"),
                }
            }
        }
        // Every kind of the list turns up over enough seeds.
        let kinds: Vec<FaultKind> = (0..40)
            .flat_map(|s| draw(&draws, 4, s))
            .map(|f| f.kind())
            .collect();
        for k in [
            FaultKind::SetpointDrop,
            FaultKind::StateDelay,
            FaultKind::AgentCrash,
        ] {
            assert!(kinds.contains(&k), "{k:?}");
        }
    }

    #[test]
    fn an_entry_draws_the_same_whatever_follows_it() {
        let first = vec![entry(vec![FaultKind::SetpointDrop])];
        let mut both = first.clone();
        both.push(entry(vec![FaultKind::AgentCrash]));
        for seed in 0..10 {
            let alone = draw(&first, 4, seed);
            let with: Vec<Fault> = draw(&both, 4, seed)
                .into_iter()
                .filter(|f| f.kind() == FaultKind::SetpointDrop)
                .collect();
            assert_eq!(alone, with);
        }
    }

    #[test]
    fn no_fault_starts_within_the_quiet_window_after_a_crash() {
        let crash = |at: f64| {
            Fault {
                spec: FaultSpec::AgentCrash,
                ..one(&entry(vec![FaultKind::AgentCrash]), 4, &mut Rng::new(1))
            }
            .with_at(at)
        };
        let drop =
            |at: f64| one(&entry(vec![FaultKind::SetpointDrop]), 4, &mut Rng::new(2)).with_at(at);
        let mut f = vec![
            drop(1.0),
            crash(2.0),
            drop(2.0),
            drop(4.5),
            crash(6.0),
            drop(9.0),
            drop(13.5),
        ];
        keep_quiet(&mut f, 5.0, 15.0);
        let got: Vec<(FaultKind, f64)> = f.iter().map(|f| (f.kind(), f.at)).collect();
        use FaultKind::{AgentCrash as C, SetpointDrop as D};
        // 2.0 and 4.5 move to 7.0, into the window of the crash at 6.0 (which itself moves to
        // 7.0: crashes cut each other too), and on to 12.0; 13.5 is past 12.0; 12.0 + 5 > 15.
        assert_eq!(
            got,
            vec![
                (D, 1.0),
                (C, 2.0),
                (C, 7.0),
                (D, 12.0),
                (D, 12.0),
                (D, 12.0),
                (D, 13.5)
            ]
        );
        let mut f = vec![crash(12.0), drop(12.5)];
        keep_quiet(&mut f, 5.0, 15.0);
        assert_eq!(f.len(), 1, "a fault pushed past the run's end is left out");
        let mut f = vec![crash(2.0), drop(3.0)];
        keep_quiet(&mut f, 0.0, 15.0);
        assert_eq!(f[1].at, 3.0, "no window: nothing moves");
    }

    #[test]
    fn an_entry_that_cannot_draw_valid_faults_is_named() {
        let ok = entry(vec![FaultKind::SetpointDrop]);
        assert_eq!(validate(0, &ok, 4, 10.0), Ok(()));
        let bad = |f: &dyn Fn(&mut Draw)| {
            let mut d = ok.clone();
            f(&mut d);
            validate(2, &d, 4, 10.0).unwrap_err()
        };
        assert_eq!(bad(&|d| d.at = [4.0, 12.0]).0, "draw[2].at");
        assert_eq!(bad(&|d| d.at = [5.0, 4.0]).0, "draw[2].at");
        assert_eq!(bad(&|d| d.count = [3, 1]).0, "draw[2].count");
        assert_eq!(bad(&|d| d.probability = None).0, "draw[2].probability");
        assert_eq!(
            bad(&|d| d.probability = Some([0.5, 1.5])).0,
            "draw[2].probability"
        );
        assert_eq!(bad(&|d| d.duration = None).0, "draw[2].duration");
        assert_eq!(bad(&|d| d.uav = UavPick::List(vec![1, 4])).0, "draw[2].uav");
        assert_eq!(
            bad(&|d| d.kind = Kinds::One(FaultKind::LinkCut)).0,
            "draw[2].kind"
        );
        let crash_all = bad(&|d| {
            d.kind = Kinds::One(FaultKind::AgentCrash);
            d.uav = UavPick::Word(UavWord::All);
        });
        assert!(crash_all.1.contains("one UAV"), "{crash_all:?}");
        let long = bad(&|d| {
            d.kind = Kinds::One(FaultKind::StateDelay);
            d.delay = Some([0.1, 0.2]);
            d.jitter = Some([0.0, 0.1]);
        });
        assert_eq!(long.0, "draw[2].delay");
    }
}
