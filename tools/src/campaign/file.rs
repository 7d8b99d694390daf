//! The campaign file (docs/ARCHITECTURE.md §6.2): TOML, loaded and validated once, with errors
//! that name the file, the key and the line as the scenario loader's do. Nothing runs on a bad
//! campaign.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml_edit::{Item, Value};

use encircle_runtime::expect::Expect;
use encircle_runtime::scenario::{
    key_and_line_at, line_of_key, FaultKind, Scenario, ScenarioError, ScenarioSource,
};

use super::draw::{self, Draw};

/// What was wrong with a campaign: where, which key, and what is allowed.
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignError {
    /// The campaign file, or the base scenario's.
    pub origin: String,
    pub line: Option<usize>,
    pub key: Option<String>,
    pub message: String,
}

impl fmt::Display for CampaignError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.origin)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        write!(f, ": ")?;
        if let Some(key) = &self.key {
            write!(f, "{key}: ")?;
        }
        write!(f, "{}", self.message)
    }
}

impl std::error::Error for CampaignError {}

/// `[check]`: the timing contract's limits each run is checked against (the `--check` flags of
/// `encircle run`); their defaults are the command's.
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    pub max_misses: u64,
    pub max_inner_miss_rate: f64,
    pub max_plant_overrun_rate: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_misses: 0,
            max_inner_miss_rate: 0.001,
            max_plant_overrun_rate: 0.01,
        }
    }
}

impl Limits {
    /// The flags of `encircle run` that check a run against these limits.
    pub fn argv(&self) -> Vec<String> {
        encircle_monitor::ContractArgs {
            check: true,
            max_misses: self.max_misses,
            max_inner_miss_rate: self.max_inner_miss_rate,
            max_plant_overrun_rate: self.max_plant_overrun_rate,
        }
        .argv()
    }
}

/// The file as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    name: Option<String>,
    /// The base scenario, relative to the campaign file; absent: the built-in paper case.
    #[serde(default)]
    scenario: Option<PathBuf>,
    /// `[set]`: overrides of the base scenario, as `--set` (read from the document itself).
    #[serde(default)]
    #[allow(dead_code)]
    set: Option<serde::de::IgnoredAny>,
    seeds: u64,
    #[serde(default)]
    first_seed: u64,
    /// Wall seconds a run may take before it is killed and counted as timed out.
    #[serde(default)]
    timeout: Option<f64>,
    /// Most candidate runs spent shrinking one failure.
    #[serde(default)]
    shrink_runs: Option<usize>,
    /// s after each drawn `agent_crash` in which no other drawn fault starts (default 0: none),
    /// so that every crash's re-forming is judged (`draw::keep_quiet`).
    #[serde(default)]
    quiet_after_crash: f64,
    #[serde(default)]
    check: Limits,
    #[serde(default)]
    draw: Vec<Draw>,
    #[serde(default)]
    expect: Vec<Expect>,
}

/// A loaded campaign.
#[derive(Debug, Clone)]
pub struct Campaign {
    pub name: String,
    pub path: PathBuf,
    /// The base scenario with `[set]` applied, in lockstep.
    pub base: Scenario,
    pub seeds: u64,
    pub first_seed: u64,
    pub draws: Vec<Draw>,
    /// `[[expect]]`: applied to every run (a rule after a fault kind only to runs that drew it).
    pub rules: Vec<Expect>,
    pub limits: Limits,
    pub timeout_s: f64,
    pub shrink_runs: usize,
    /// s after a drawn crash in which no other drawn fault starts.
    pub quiet_after_crash: f64,
}

/// Most seeds in one campaign.
pub const MAX_SEEDS: u64 = 100_000;
const DEFAULT_SHRINK_RUNS: usize = 16;

impl Campaign {
    /// Reads, parses and validates the campaign at `path` and its base scenario.
    pub fn load(path: &Path) -> Result<Self, CampaignError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| CampaignError {
            origin: origin.clone(),
            line: None,
            key: None,
            message: format!("cannot read the campaign file: {e}"),
        })?;
        Self::parse(path, &text)
    }

    /// Parses and validates campaign `text`, read from `path` (the base scenario's path is
    /// relative to it).
    pub fn parse(path: &Path, text: &str) -> Result<Self, CampaignError> {
        let at = Located {
            origin: path.display().to_string(),
            text,
        };
        let file: File = toml_edit::de::from_str(text).map_err(|e| {
            let (key, line) = match e.span() {
                Some(s) => {
                    let (k, l) = key_and_line_at(text, s);
                    (k, Some(l))
                }
                None => (None, None),
            };
            at.error(key, line, first_line(e.message()))
        })?;
        let sets = at.sets()?;
        let base = at.base(path, file.scenario.as_deref(), &sets)?;
        let name = file.name.clone().unwrap_or_else(|| {
            let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned());
            stem.unwrap_or_else(|| "campaign".into())
        });
        at.validate(&file, &base)?;
        let timeout_s = file.timeout.unwrap_or(60.0 + 10.0 * base.timing.duration);
        Ok(Self {
            name,
            path: path.into(),
            base,
            seeds: file.seeds,
            first_seed: file.first_seed,
            draws: file.draw,
            rules: file.expect,
            limits: file.check,
            timeout_s,
            shrink_runs: file.shrink_runs.unwrap_or(DEFAULT_SHRINK_RUNS),
            quiet_after_crash: file.quiet_after_crash,
        })
    }

    /// The seeds, in order.
    pub fn seed_list(&self) -> Vec<u64> {
        (0..self.seeds).map(|k| self.first_seed + k).collect()
    }

    /// The scenario of seed `seed`: the base with its drawn faults (in onset order) and the
    /// campaign's rules that apply (a rule after a fault kind only when the run has one).
    pub fn scenario_for(&self, seed: u64) -> Scenario {
        let mut s = self.base.clone();
        s.name = format!("{}-seed-{seed}", self.name);
        let mut drawn = draw::draw(&self.draws, s.swarm.n, seed);
        draw::keep_quiet(&mut drawn, self.quiet_after_crash, s.timing.duration);
        s.fault.extend(drawn);
        s.fault.sort_by(|a, b| a.at.total_cmp(&b.at));
        let kinds: Vec<FaultKind> = s.fault.iter().map(|f| f.kind()).collect();
        s.expect
            .extend(self.rules.iter().filter(|r| applies(r, &kinds)).cloned());
        s
    }
}

/// Whether a rule applies to a run with faults of `kinds`: one after a fault kind the run does
/// not have would hold vacuously, and a scenario refuses it.
pub fn applies(rule: &Expect, kinds: &[FaultKind]) -> bool {
    match rule.after.as_deref() {
        Some(after) => FaultKind::ALL
            .iter()
            .find(|k| k.name() == after)
            .is_none_or(|k| kinds.contains(k)),
        None => true,
    }
}

/// The campaign text and where it came from, for errors.
struct Located<'a> {
    origin: String,
    text: &'a str,
}

impl Located<'_> {
    fn error(&self, key: Option<String>, line: Option<usize>, message: &str) -> CampaignError {
        CampaignError {
            origin: self.origin.clone(),
            line,
            key,
            message: message.into(),
        }
    }

    /// An error at `key`, with the line it is written on.
    fn at_key(&self, key: &str, message: &str) -> CampaignError {
        self.error(Some(key.into()), line_of_key(self.text, key), message)
    }

    /// `[set]` flattened to `--set` assignments (`timing.duration=10`), in file order.
    fn sets(&self) -> Result<Vec<(String, String)>, CampaignError> {
        let doc: toml_edit::DocumentMut = self
            .text
            .parse()
            .map_err(|_| self.error(None, None, "not valid TOML"))?;
        let mut out = Vec::new();
        match doc.get("set") {
            None => {}
            Some(Item::Table(t)) => flatten(&t.iter().collect::<Vec<_>>(), "", &mut out),
            Some(Item::Value(Value::InlineTable(t))) => {
                let t = t.clone().into_table();
                flatten(&t.iter().collect::<Vec<_>>(), "", &mut out);
            }
            Some(_) => {
                return Err(self.at_key(
                    "set",
                    "is not a table: write [set] with scenario keys, as `--set` takes them",
                ))
            }
        }
        Ok(out)
    }

    /// The base scenario with `sets` applied, forced to lockstep.
    fn base(
        &self,
        path: &Path,
        scenario: Option<&Path>,
        sets: &[(String, String)],
    ) -> Result<Scenario, CampaignError> {
        let from_scenario = |e: ScenarioError| CampaignError {
            origin: e.origin,
            line: e.line,
            key: e.key,
            message: e.message,
        };
        let mut source = match scenario {
            Some(p) => {
                let dir = path.parent().unwrap_or(Path::new("."));
                ScenarioSource::from_file(&dir.join(p)).map_err(from_scenario)?
            }
            None => ScenarioSource::builtin(),
        };
        for (key, assignment) in sets {
            source
                .set(assignment)
                .map_err(|e| self.at_key(&format!("set.{key}"), &e.message))?;
        }
        source.set("timing.mode=lockstep").map_err(from_scenario)?;
        source.load().map_err(|e| match &e.via_set {
            Some(_) => {
                let key = e.key.clone().unwrap_or_default();
                self.at_key(&format!("set.{key}"), &e.message)
            }
            None => from_scenario(e),
        })
    }

    fn validate(&self, file: &File, base: &Scenario) -> Result<(), CampaignError> {
        if file.seeds == 0 || file.seeds > MAX_SEEDS {
            return Err(self.at_key(
                "seeds",
                &format!("= {}: allowed 1..={MAX_SEEDS}", file.seeds),
            ));
        }
        if file.first_seed.checked_add(file.seeds).is_none() || file.first_seed > i64::MAX as u64 {
            return Err(self.at_key("first_seed", "is too large"));
        }
        if let Some(t) = file.timeout {
            if !(t.is_finite() && t > 0.0) {
                return Err(self.at_key("timeout", &format!("= {t}: allowed > 0 s")));
            }
        }
        let q = file.quiet_after_crash;
        if !(q.is_finite() && q >= 0.0 && q <= base.timing.duration) {
            return Err(self.at_key(
                "quiet_after_crash",
                &format!(
                    "= {q}: allowed 0 ≤ quiet_after_crash ≤ the run's timing.duration = {} s",
                    base.timing.duration
                ),
            ));
        }
        let c = &file.check;
        for (k, v) in [
            ("check.max_inner_miss_rate", c.max_inner_miss_rate),
            ("check.max_plant_overrun_rate", c.max_plant_overrun_rate),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(self.at_key(k, &format!("= {v}: allowed 0..=1")));
            }
        }
        let (n, duration) = (base.swarm.n, base.timing.duration);
        for (i, d) in file.draw.iter().enumerate() {
            draw::validate(i, d, n, duration).map_err(|(k, m)| self.at_key(&k, &m))?;
        }
        let mut kinds: Vec<FaultKind> = base.fault.iter().map(|f| f.kind()).collect();
        kinds.extend(file.draw.iter().flat_map(|d| d.kind.list().iter().copied()));
        for (i, e) in file.expect.iter().enumerate() {
            encircle_runtime::expect::validate(i, e, &kinds)
                .map_err(|(k, m)| self.at_key(&k, &m))?;
        }
        Ok(())
    }
}

/// Dotted `key=value` assignments of a table's values, nested tables flattened.
fn flatten(items: &[(&str, &Item)], prefix: &str, out: &mut Vec<(String, String)>) {
    for (k, item) in items {
        let key = format!("{prefix}{k}");
        match item {
            Item::Table(t) => flatten(&t.iter().collect::<Vec<_>>(), &format!("{key}."), out),
            Item::Value(Value::InlineTable(t)) => {
                let t = t.clone().into_table();
                flatten(&t.iter().collect::<Vec<_>>(), &format!("{key}."), out);
            }
            Item::Value(v) => {
                let mut v = v.clone();
                v.decor_mut().clear();
                out.push((key.clone(), format!("{key}={v}")));
            }
            _ => {}
        }
    }
}

fn first_line(s: &str) -> &str {
    s.trim().lines().next().unwrap_or("")
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "name = \"t\"\nseeds = 3\nfirst_seed = 10\n\
        [set]\nswarm.n = 4\ntiming.duration = 8.0\n\
        plant.initial = [[2.0, 0.3], [-0.4, 1.9], [-2.2, -0.5], [0.6, -1.7]]\n\
        [check]\nmax_misses = 100\n\
        [[draw]]\nkind = [\"agent_crash\", \"setpoint_drop\"]\nat = [1.0, 4.0]\n\
        duration = [0.5, 1.0]\nprobability = [0.2, 0.6]\ncount = [1, 2]\n\
        [[expect]]\nname = \"fs\"\nafter = \"agent_crash\"\nexpect = \"failsafe_entered\"\nwithin = 0.3\n";

    fn parse(text: &str) -> Result<Campaign, CampaignError> {
        Campaign::parse(Path::new("c.toml"), text)
    }

    #[test]
    fn a_campaign_loads_with_its_overrides_in_lockstep() {
        let c = parse(GOOD).unwrap();
        assert_eq!(c.base.swarm.n, 4);
        assert_eq!(c.base.timing.duration, 8.0);
        assert_eq!(
            c.base.timing.mode,
            encircle_runtime::scenario::Mode::Lockstep
        );
        assert_eq!(c.seed_list(), vec![10, 11, 12]);
        assert_eq!(c.limits.max_misses, 100);
        assert_eq!(c.timeout_s, 140.0);
        // Same seed, same scenario; the crash rule only where a crash was drawn.
        for seed in c.seed_list() {
            let s = c.scenario_for(seed);
            assert_eq!(s, c.scenario_for(seed));
            let crash = s.fault.iter().any(|f| f.kind() == FaultKind::AgentCrash);
            assert_eq!(s.expect.len(), usize::from(crash));
            // It loads as a scenario of its own.
            let text = ScenarioSource::resolved_toml(&s);
            let back = ScenarioSource::from_str("r", &text)
                .unwrap()
                .load()
                .unwrap();
            assert_eq!(back, s);
        }
    }

    #[test]
    fn a_bad_campaign_names_its_key_and_line() {
        let err = |from: &str, to: &str| {
            assert!(GOOD.contains(from), "{from}");
            parse(&GOOD.replace(from, to)).unwrap_err()
        };
        let e = err("seeds = 3", "seeds = 3\nnope = 1");
        assert_eq!(e.line, Some(3), "{e}");
        assert!(e.message.contains("unknown field"), "{e}");
        let e = err("at = [1.0, 4.0]", "at = [1.0, 9.0]");
        assert_eq!(e.key.as_deref(), Some("draw[0].at"), "{e}");
        assert_eq!(e.line, Some(12), "{e}");
        assert!(e.to_string().starts_with("c.toml:12: draw[0].at: "), "{e}");
        let e = err("swarm.n = 4", "swarm.nn = 4");
        assert_eq!(e.key.as_deref(), Some("set.swarm.nn"), "{e}");
        assert_eq!(e.line, Some(5), "{e}");
        let e = err("swarm.n = 4", "swarm.n = 0");
        assert_eq!(e.key.as_deref(), Some("set.swarm.n"), "{e}");
        let e = err("within = 0.3", "within = -1.0");
        assert_eq!(e.key.as_deref(), Some("expect[0].within"), "{e}");
        let e = err("seeds = 3", "seeds = 0");
        assert_eq!((e.key.as_deref(), e.line), (Some("seeds"), Some(2)), "{e}");
        let e = err("seeds = 3", "seeds = 3\nquiet_after_crash = -1.0");
        assert_eq!(
            (e.key.as_deref(), e.line),
            (Some("quiet_after_crash"), Some(3)),
            "{e}"
        );
        assert!(e.message.contains("timing.duration"), "{e}");
        let e = err("count = [1, 2]", "count = [1, \"x\"]");
        assert!(e.line.is_some(), "{e}");
        let e = err(
            "kind = [\"agent_crash\", \"setpoint_drop\"]",
            "kind = \"link_cut\"",
        );
        assert_eq!(e.key.as_deref(), Some("draw[0].kind"), "{e}");
    }
}
