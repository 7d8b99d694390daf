//! Crash hygiene: finds the domains of runs whose every process has died (a SIGKILLed launcher
//! takes its children with it but leaves their iceoryx2 files behind) and removes their files in
//! `/dev/shm` and their [`RunDir`]. Every process start sweeps the host through [`sweep_host`]
//! (called by [`Domain::node`](crate::service::Domain::node), once, before any loop), and
//! `encircle clean` does it on demand.
//!
//! A sweep sees only the caller's runs: the run directories in the caller's runtime root, and
//! the `/dev/shm` files the caller owns. Removal never follows a link and leaves alone, and
//! reports, whatever is not the caller's ([`crate::private`]).
//!
//! The decision is [`verdict`], a pure function of what the node list says and of the directory's
//! age; the rest only gathers its inputs and removes files. A domain is never removed while a node
//! of it is alive, and a domain without a node yet (a launcher between making the directory and
//! its node) is left alone for [`GRACE`]. Node creation and sweeping hold one lock per user
//! ([`HostLock`]), so that a sweeper never sees a domain half-way through a process's start.

use std::collections::HashSet;
use std::fs::File;
use std::os::unix::fs::OpenOptionsExt;
use std::path::Path;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use iceoryx2::prelude::*;

use crate::contract::{prefix_of_id, DomainFiles};
use crate::paths::{is_domain_id, RunDir, RuntimeRoot};
use crate::private::{self, Kind, LeftAlone, Removal};
use crate::service::{Domain, Svc};

/// How long a domain without any live or dead node, or a `/dev/shm` prefix without a directory,
/// is taken to be starting: a launcher makes its node within milliseconds of the directory.
pub const GRACE: Duration = Duration::from_secs(10);

/// Where iceoryx2 keeps every domain's shared memory.
pub const SHM_DIR: &str = "/dev/shm";

/// What the node list of a domain says.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Nodes {
    pub alive: usize,
    pub dead: usize,
    /// Nodes of another user's processes: their liveness cannot be told, so they count as alive.
    pub inaccessible: usize,
    /// Nodes whose files are incomplete: being created, or their process died while creating.
    pub undefined: usize,
}

/// Whether a domain may be removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// A process of it is alive (or cannot be told dead).
    Live,
    /// No node proves it live or dead, and it is younger than the grace age: it may be starting.
    Young,
    /// Every process of it is dead: its files may go.
    Dead,
}

/// The decision. `nodes` is `None` when the node list could not be read (a node being created
/// or removed meanwhile): that proves nothing dead, so the domain is live. `age` is the time
/// since the domain's directory last changed (`None` when it cannot be told, e.g. a clock step
/// put it in the future: then it counts as young).
pub fn verdict(nodes: Option<Nodes>, age: Option<Duration>, grace: Duration) -> Verdict {
    let Some(nodes) = nodes else {
        return Verdict::Live;
    };
    if nodes.alive > 0 || nodes.inaccessible > 0 {
        return Verdict::Live;
    }
    if nodes.dead > 0 && nodes.undefined == 0 {
        return Verdict::Dead;
    }
    match age {
        Some(a) if a >= grace => Verdict::Dead,
        _ => Verdict::Young,
    }
}

/// One domain of the caller's found on the host: a run's directory and its `/dev/shm` files, or
/// (`dir` false) `/dev/shm` files of an Encircle prefix whose directory is gone.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Found {
    /// The domain id: the directory's name and the heart of the prefix.
    pub id: String,
    /// The domain's key (run id, or `<run id>.far`), as its directory names it.
    pub key: Option<String>,
    pub dir: bool,
    pub prefix: String,
    pub verdict: Verdict,
    /// Files in `/dev/shm` and under the directory.
    pub files: u64,
    pub bytes: u64,
}

impl Found {
    /// The key, or the domain id, for a domain whose directory does not name its run.
    pub fn label(&self) -> &str {
        self.key.as_deref().unwrap_or(&self.id)
    }
}

/// What a survey of the caller's runs saw.
#[derive(Debug, Default, Clone)]
pub struct Survey {
    pub found: Vec<Found>,
    /// Entries of the runtime root that are no run directory of the caller's and look like one
    /// (a link, another user's entry): reported, never touched.
    pub odd: Vec<LeftAlone>,
}

/// The lock of this user's domains (`<runtime root>/.lock`), held while a process creates its
/// node and while it sweeps.
pub struct HostLock(#[allow(dead_code)] File);

impl HostLock {
    /// Waits for the lock; `None` when the lock file cannot be opened (then nobody sweeps).
    pub fn take() -> Option<Self> {
        let root = RuntimeRoot::open().ok()?;
        let file = File::options()
            .create(true)
            .truncate(false)
            .write(true)
            .mode(0o600)
            .custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC)
            .open(root.path().join(".lock"))
            .ok()?;
        file.lock().ok()?;
        Some(Self(file))
    }
}

/// Whether `name` starts with an Encircle domain's prefix (`iox2_e` and 12 hex digits and `_`,
/// [`Domain::prefix_for`]); returns the prefix.
pub fn encircle_prefix(name: &str) -> Option<&str> {
    let p = name.get(..19)?;
    let hex = p.strip_prefix("iox2_e")?.strip_suffix('_')?;
    (hex.len() == 12 && hex.bytes().all(|b| b.is_ascii_hexdigit())).then_some(p)
}

/// Every domain of the caller's on the host, with its verdict, and what looked odd.
pub fn survey(grace: Duration) -> Survey {
    let me = private::euid();
    let shm: Vec<_> = (private::list_prefixed(Path::new(SHM_DIR), "iox2_e").into_iter())
        .filter(|f| f.1 == me)
        .collect();
    let mut out = Survey::default();
    let mut prefixes = HashSet::new();
    for id in run_dirs(&mut out.odd) {
        let prefix = prefix_of_id(&id);
        // Its files are the domain's, whatever its node list says: never orphans.
        prefixes.insert(prefix.clone());
        let dir = RunDir::of_id(&id);
        let v = verdict(node_states(&id), age_of(dir.root()), grace);
        let (files, bytes) = tree_size(dir.root());
        let (shm_n, shm_bytes, _) = prefix_size(&shm, &prefix);
        out.found.push(Found {
            key: dir.read_key(),
            verdict: v,
            id,
            dir: true,
            prefix,
            files: files + shm_n,
            bytes: bytes + shm_bytes,
        });
    }
    let mut orphans: Vec<&str> = (shm.iter())
        .filter_map(|(name, ..)| encircle_prefix(name))
        .filter(|p| !prefixes.contains(*p))
        .collect();
    orphans.sort_unstable();
    orphans.dedup();
    for prefix in orphans {
        let (files, bytes, newest) = prefix_size(&shm, prefix);
        let age = newest.and_then(|t| SystemTime::now().duration_since(t).ok());
        out.found.push(Found {
            id: prefix[6..18].to_string(),
            key: None,
            dir: false,
            prefix: prefix.to_string(),
            verdict: verdict(Some(Nodes::default()), age, grace),
            files,
            bytes,
        });
    }
    out
}

/// Removes a domain's files: its `/dev/shm` files and its directory, the caller's only.
pub fn remove(found: &Found) -> Removal {
    remove_domain(&found.id)
}

/// Removes the files of the domain `id` that the caller owns, following no link: its
/// `/dev/shm` files and its run directory. Files that vanish meanwhile (another sweeper) are not
/// an error.
pub fn remove_domain(id: &str) -> Removal {
    let mut removal = private::remove_prefixed(Path::new(SHM_DIR), &prefix_of_id(id));
    if let Ok(root) = RuntimeRoot::open() {
        removal.absorb(private::remove_tree(&root, id));
    }
    removal
}

/// What one sweep removed.
#[derive(Debug, Default, Clone)]
pub struct Swept {
    pub removed: Vec<Found>,
    /// What it found and left alone: odd entries of the root, and what removal left.
    pub left: Vec<LeftAlone>,
    pub took: Duration,
}

impl Swept {
    pub fn files(&self) -> u64 {
        self.removed.iter().map(|f| f.files).sum()
    }
    pub fn bytes(&self) -> u64 {
        self.removed.iter().map(|f| f.bytes).sum()
    }
}

/// Removes every dead domain of the caller's but `own` (the caller's domain key, whose dead
/// nodes iceoryx2's own clean-up handles). The caller holds the [`HostLock`].
pub fn sweep_dead(own: Option<&str>) -> Swept {
    let start = Instant::now();
    let own_id = own.map(crate::paths::domain_id);
    let survey = survey(GRACE);
    let mut left = survey.odd;
    let removed: Vec<Found> = (survey.found.into_iter())
        .filter(|f| f.verdict == Verdict::Dead && Some(&f.id) != own_id.as_ref())
        .collect();
    for f in &removed {
        left.extend(remove(f).left);
    }
    Swept {
        removed,
        left,
        took: start.elapsed(),
    }
}

/// A process start's sweep: removes every dead domain of the caller's but `own`, and logs once
/// what it removed and what it left alone.
pub fn sweep_host(own: &str) {
    let swept = sweep_dead(Some(own));
    if !swept.removed.is_empty() {
        let runs: Vec<&str> = swept.removed.iter().map(Found::label).collect();
        tracing::info!(
            runs = ?runs,
            files = swept.files(),
            bytes = swept.bytes(),
            took_ms = swept.took.as_secs_f64() * 1e3,
            "removed the files of dead runs"
        );
    }
    for l in &swept.left {
        tracing::warn!(path = %l.path.display(), why = %l.why, "left alone by the sweep");
    }
}

/// The domain ids of the run directories in the caller's runtime root; entries that look like
/// one but are a link or another user's go to `odd`.
fn run_dirs(odd: &mut Vec<LeftAlone>) -> Vec<String> {
    let Ok(mut root) = RuntimeRoot::open() else {
        return Vec::new();
    };
    let me = private::euid();
    let mut ids = Vec::new();
    for (name, facts) in root.entries() {
        let Some(facts) = facts.filter(|_| is_domain_id(&name)) else {
            continue;
        };
        let path = root.path().join(&name);
        let why = match facts.kind {
            Kind::Dir if facts.owner == me => {
                ids.push(name);
                continue;
            }
            Kind::Symlink => "it is a symbolic link".to_string(),
            _ if facts.owner != me => format!("it belongs to {}", private::user_name(facts.owner)),
            _ => "it is not a directory".to_string(),
        };
        odd.push(LeftAlone { path, why });
    }
    ids
}

/// The node states of domain `id`; `None` if its configuration cannot be made.
fn node_states(id: &str) -> Option<Nodes> {
    let config = Domain::config_of(&DomainFiles::of_id(id)).ok()?;
    let mut nodes = Nodes::default();
    Node::<Svc>::list(&config, |state| {
        match state {
            NodeState::Alive(_) => nodes.alive += 1,
            NodeState::Dead(_) => nodes.dead += 1,
            NodeState::Inaccessible(_) => nodes.inaccessible += 1,
            NodeState::Undefined(_) => nodes.undefined += 1,
        }
        CallbackProgression::Continue
    })
    .ok()?;
    Some(nodes)
}

/// Count, bytes and newest modification time of the files starting with `prefix`.
fn prefix_size(shm: &[(String, u32, u64, i64)], prefix: &str) -> (u64, u64, Option<SystemTime>) {
    shm.iter()
        .filter(|(name, ..)| name.starts_with(prefix))
        .fold((0, 0, None), |(n, b, t), (_, _, len, m)| {
            let m = u64::try_from(*m)
                .ok()
                .map(|s| UNIX_EPOCH + Duration::from_secs(s));
            (n + 1, b + len, t.max(m))
        })
}

/// Files and bytes under `dir`, not following links.
fn tree_size(dir: &Path) -> (u64, u64) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return (0, 0);
    };
    entries
        .flatten()
        .fold((0, 0), |(n, b), e| match e.file_type() {
            Ok(t) if t.is_dir() => {
                let (n2, b2) = tree_size(&e.path());
                (n + n2, b + b2)
            }
            _ => (n + 1, b + e.metadata().map_or(0, |m| m.len())),
        })
}

/// Time since `dir` last changed.
fn age_of(dir: &Path) -> Option<Duration> {
    let modified = std::fs::symlink_metadata(dir).ok()?.modified().ok()?;
    SystemTime::now().duration_since(modified).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: Duration = GRACE;
    const OLD: Option<Duration> = Some(Duration::from_secs(60));
    const NEW: Option<Duration> = Some(Duration::from_secs(1));

    fn nodes(alive: usize, dead: usize, inaccessible: usize, undefined: usize) -> Option<Nodes> {
        Some(Nodes {
            alive,
            dead,
            inaccessible,
            undefined,
        })
    }

    #[test]
    fn a_domain_whose_node_list_cannot_be_read_is_live_however_old() {
        assert_eq!(verdict(None, OLD, G), Verdict::Live);
        assert_eq!(verdict(None, None, G), Verdict::Live);
    }

    #[test]
    fn a_domain_with_a_live_node_is_live_however_old_and_however_many_are_dead() {
        assert_eq!(verdict(nodes(1, 0, 0, 0), OLD, G), Verdict::Live);
        assert_eq!(verdict(nodes(1, 999, 0, 3), OLD, G), Verdict::Live);
        assert_eq!(verdict(nodes(1, 5, 0, 0), NEW, G), Verdict::Live);
    }

    #[test]
    fn a_node_whose_liveness_cannot_be_told_keeps_its_domain() {
        assert_eq!(verdict(nodes(0, 4, 1, 0), OLD, G), Verdict::Live);
    }

    #[test]
    fn a_domain_whose_every_node_is_dead_is_dead_even_when_young() {
        assert_eq!(verdict(nodes(0, 4, 0, 0), NEW, G), Verdict::Dead);
        assert_eq!(verdict(nodes(0, 1, 0, 0), None, G), Verdict::Dead);
    }

    #[test]
    fn a_domain_without_nodes_is_starting_until_the_grace_age() {
        assert_eq!(verdict(Some(Nodes::default()), NEW, G), Verdict::Young);
        assert_eq!(verdict(Some(Nodes::default()), Some(G), G), Verdict::Dead);
        assert_eq!(verdict(Some(Nodes::default()), OLD, G), Verdict::Dead);
        assert_eq!(verdict(Some(Nodes::default()), None, G), Verdict::Young);
    }

    #[test]
    fn a_node_being_created_keeps_its_domain_until_the_grace_age() {
        assert_eq!(verdict(nodes(0, 3, 0, 1), NEW, G), Verdict::Young);
        assert_eq!(verdict(nodes(0, 3, 0, 1), OLD, G), Verdict::Dead);
    }

    #[test]
    fn only_encircle_prefixes_are_recognised() {
        let p = Domain::prefix_for("r1");
        let file = format!("{p}0354a2_79228.data");
        assert_eq!(encircle_prefix(&file), Some(p.as_str()));
        assert_eq!(
            encircle_prefix("iox2_0354a209029e7d094a819e2d4030ea.service"),
            None
        );
        assert_eq!(encircle_prefix("iox2_e4f11d6c2378_short"), None);
        assert_eq!(encircle_prefix("iox2_e4f11d6c23787x_bad"), None);
        assert_eq!(encircle_prefix("iox2_eZf11d6c23787_bad"), None);
        assert_eq!(encircle_prefix("sem.other"), None);
    }
}
