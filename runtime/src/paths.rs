//! The files of a run on its host, in one place: every process that writes or reads one names it
//! through [`RunDir`], so that the names are one protocol.
//!
//! Each user's runs live in a directory only that user can enter, the [`RuntimeRoot`]:
//! `$XDG_RUNTIME_DIR/encircle` when that variable is set, else `/tmp/encircle-<uid>`. A run's
//! directory is `<root>/<domain id>/`, where the domain id ([`domain_id`]) is 12 hex digits of a
//! hash of the user and the domain's key (the run id, or `<run id>.far` for the far side of a
//! link); the same digits make the domain's iceoryx2 file prefix (`iox2_e<id>_`), so two users
//! never share a file even with the same run id. The directory is iceoryx2's root directory of
//! the domain, and the id is short because iceoryx2 puts Unix sockets under it, whose paths hold
//! at most 107 bytes: `<root>/<id>/<prefix><30 digits>.event` leaves [`MAX_ROOT_LEN`] bytes for
//! the root. The directory's `key` file names the run, for `encircle clean`.
//!
//! The root and every run directory are checked before use ([`crate::private`]): a real
//! directory, the caller's, writable by nobody else.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::private::{self, Made, PrivateDir, UnsafeDir};

/// The name of Encircle's directory under `$XDG_RUNTIME_DIR`.
pub const XDG_SUBDIR: &str = "encircle";

/// The longest runtime root path (with its trailing `/`) under which iceoryx2's socket paths
/// fit in 107 bytes: 107 − (12 + 1) for the run's directory − 19 for the prefix − 30 for the
/// socket's id − 6 for `.event`.
pub const MAX_ROOT_LEN: usize = 107 - 13 - 19 - 30 - 6;

/// The 12 hex digits that name the domain `key` of user `uid`: the low 48 bits of 64-bit
/// FNV-1a over the bytes of `<uid>:<key>` (uid in decimal), lower-case.
pub fn domain_id_of(uid: u32, key: &str) -> String {
    format!("{:012x}", fnv1a_48(format!("{uid}:{key}").as_bytes()))
}

/// The low 48 bits of the 64-bit FNV-1a hash of `bytes`.
pub fn fnv1a_48(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h & 0xffff_ffff_ffff
}

/// The domain id of `key` for this process's user.
pub fn domain_id(key: &str) -> String {
    domain_id_of(private::euid(), key)
}

/// Whether `name` is a domain id (12 lower-case hex digits): a run directory's name.
pub fn is_domain_id(name: &str) -> bool {
    name.len() == 12 && name.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f'))
}

/// Where a user's runs live.
pub struct RuntimeRoot;

impl RuntimeRoot {
    /// The runtime root for `uid`, given `$XDG_RUNTIME_DIR` (ignored when empty or relative, as
    /// the XDG specification says).
    pub fn locate(xdg_runtime_dir: Option<&str>, uid: u32) -> PathBuf {
        match xdg_runtime_dir.filter(|d| d.starts_with('/')) {
            Some(d) => Path::new(d).join(XDG_SUBDIR),
            None => PathBuf::from(format!("/tmp/encircle-{uid}")),
        }
    }

    /// This process's runtime root (from its environment, once).
    pub fn path() -> &'static Path {
        static ROOT: OnceLock<PathBuf> = OnceLock::new();
        ROOT.get_or_init(|| {
            let xdg = std::env::var("XDG_RUNTIME_DIR").ok();
            Self::locate(xdg.as_deref(), private::euid())
        })
    }

    /// The other place a run of this user might be: the root that a process with (or without)
    /// `$XDG_RUNTIME_DIR` would use. For the advice of a process that finds no run here.
    pub fn other() -> Option<PathBuf> {
        let uid = private::euid();
        let here = Self::path();
        let tmp = Self::locate(None, uid);
        if here != tmp {
            return Some(tmp);
        }
        let xdg = PathBuf::from(format!("/run/user/{uid}"));
        xdg.is_dir().then(|| xdg.join(XDG_SUBDIR))
    }

    /// Creates the runtime root if it is missing (mode 0700) and opens it, checked: a real
    /// directory of this user's that nobody else may write to, in a parent nobody else can
    /// rename it out of, short enough for iceoryx2's socket paths.
    pub fn open() -> Result<PrivateDir, UnsafeDir> {
        let path = Self::path();
        if path.as_os_str().len() + 1 > MAX_ROOT_LEN {
            return Err(UnsafeDir {
                path: path.into(),
                refusal: None,
                facts: None,
                io: Some(format!(
                    "the path is longer than the {} bytes that leave room for iceoryx2's socket \
                     paths (107 bytes); set XDG_RUNTIME_DIR to a shorter directory, or unset it \
                     to use /tmp/encircle-<uid>",
                    MAX_ROOT_LEN - 1
                )),
                parent: false,
            });
        }
        private::ensure_private(path).map(|(dir, _)| dir)
    }
}

/// The directory of one run's domain on this host.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
    id: String,
}

impl RunDir {
    /// The directory of the domain `key` (a run id, or the far side's key) of this user.
    pub fn new(key: &str) -> Self {
        Self::of_id(&domain_id(key))
    }

    /// The directory of the domain with this id.
    pub fn of_id(id: &str) -> Self {
        Self {
            root: RuntimeRoot::path().join(id),
            id: id.into(),
        }
    }

    /// The directory that holds every run's directory of this user.
    pub fn all_runs() -> &'static Path {
        RuntimeRoot::path()
    }

    /// The domain id: the directory's name.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// The directory itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The directory as iceoryx2's root path: with a trailing `/`.
    pub fn iceoryx2_root(&self) -> String {
        format!("{}/", self.root.display())
    }

    /// Whether the run exists on this host (its launcher or a process of it made the directory).
    pub fn exists(&self) -> bool {
        self.root.is_dir()
    }

    /// Creates the directory (mode 0700) in the checked runtime root, or opens it, checked like
    /// the root; writes the domain's key into it when it made it. Every process does this before
    /// it creates its iceoryx2 node, so iceoryx2 never makes (or follows) it.
    pub fn ensure(&self, key: &str) -> Result<Made, UnsafeDir> {
        let root = RuntimeRoot::open()?;
        let (_, made) = root.ensure_child(&self.id)?;
        if made == Made::Created {
            // Best effort: a directory without its key is listed by its id.
            let _ = std::fs::write(self.key_file(), format!("{key}\n"));
        }
        Ok(made)
    }

    /// The key of the domain, as its creator wrote it (`None` if it did not, or not yet).
    pub fn read_key(&self) -> Option<String> {
        let text = std::fs::read_to_string(self.key_file()).ok()?;
        Some(text.trim().to_string()).filter(|k| !k.is_empty())
    }

    fn key_file(&self) -> PathBuf {
        self.root.join("key")
    }

    /// The resolved scenario the launcher leaves for processes that attach later (`encircle
    /// monitor`, `encircle inject`).
    pub fn scenario(&self) -> PathBuf {
        self.root.join("scenario.toml")
    }

    /// The plant's epoch (CLOCK_MONOTONIC ns of tick 0, as decimal text): a restarted plant
    /// resumes its clock from it, and the tunnel maps the timeline's sim times onto it.
    pub fn plant_epoch(&self) -> PathBuf {
        self.root.join("plant.epoch")
    }

    /// The plant's declaration of the plant-side fault kinds it applies (docs/PROTOCOL.md
    /// §3.8): their names (`FaultKind::name`), one a line; the monitor gives no recovery
    /// figures for a kind it does not name, nor for any when the plant wrote none.
    pub fn plant_faults(&self) -> PathBuf {
        self.root.join("plant_faults")
    }

    /// Reads the plant's epoch, once a realtime plant has written it.
    pub fn read_plant_epoch(&self) -> Option<u64> {
        std::fs::read_to_string(self.plant_epoch())
            .ok()?
            .trim()
            .parse()
            .ok()
    }

    /// How many state subscribers the plant waits for before its first tick (decimal text),
    /// written by the launcher for an external plant (docs/PROTOCOL.md).
    pub fn expected_subscribers(&self) -> PathBuf {
        self.root.join("expect_subscribers")
    }

    /// Written by a host's tunnel once it bridges every service of its host: with its agents
    /// subscribed, the host is ready (its launcher then says `side_ready`).
    pub fn tunnel_ready(&self) -> PathBuf {
        self.root.join("tunnel.ready")
    }

    /// A file of the run's own that the contract does not name (a bench's socket, say).
    pub fn file(&self, name: &str) -> PathBuf {
        self.root.join(name)
    }
}

/// Where a run that is not under this process's runtime root is, if it can be told.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Elsewhere {
    /// Under this user's other runtime root: the launcher ran with (or without)
    /// `$XDG_RUNTIME_DIR`, and this process without (or with) it.
    OtherRoot(PathBuf),
    /// Another user's run: `/dev/shm` holds files of that user's prefix for this key.
    OtherUser(u32),
}

/// No run of a key under this user's runtime root: the error of a process that joins one.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NoRun {
    pub key: String,
    /// Where it was looked for.
    pub dir: PathBuf,
    pub elsewhere: Option<Elsewhere>,
}

impl NoRun {
    /// Looks for run `key` where this process did not: under the other runtime root of this
    /// user, then among other users' files in `/dev/shm`.
    pub fn find(key: &str) -> Self {
        let id = domain_id(key);
        let other_root = RuntimeRoot::other()
            .map(|r| r.join(&id))
            .filter(|d| d.is_dir())
            .map(Elsewhere::OtherRoot);
        Self {
            key: key.into(),
            dir: RunDir::of_id(&id).root().into(),
            elsewhere: other_root.or_else(|| other_user(key).map(Elsewhere::OtherUser)),
        }
    }
}

/// The user other than this process's whose domain `key` has files in `/dev/shm`.
fn other_user(key: &str) -> Option<u32> {
    let me = private::euid();
    let files = private::list_prefixed(Path::new(crate::sweep::SHM_DIR), "iox2_e");
    let mut owners: Vec<u32> = files.iter().map(|f| f.1).filter(|&u| u != me).collect();
    owners.sort_unstable();
    owners.dedup();
    owners.into_iter().find(|&uid| {
        let prefix = crate::contract::prefix_of_id(&domain_id_of(uid, key));
        files.iter().any(|f| f.1 == uid && f.0.starts_with(&prefix))
    })
}

impl std::fmt::Display for NoRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let me = private::user_name(private::euid());
        write!(
            f,
            "there is no run {} of {me} on this host (its directory would be {})",
            self.key,
            self.dir.display()
        )?;
        match &self.elsewhere {
            Some(Elsewhere::OtherRoot(p)) => write!(
                f,
                "; it is under {}: the run's launcher and this process disagree about \
                 XDG_RUNTIME_DIR ({} here): start every process of a run with the same \
                 XDG_RUNTIME_DIR",
                p.display(),
                std::env::var("XDG_RUNTIME_DIR").map_or("unset".into(), |v| format!("{v:?}"))
            ),
            Some(Elsewhere::OtherUser(uid)) => write!(
                f,
                "; a run {} of {} is up, and this process runs as {me}: a run's files are \
                 private to the user who started it (docs/ARCHITECTURE.md §2.7), so start \
                 this process as that user",
                self.key,
                private::user_name(*uid)
            ),
            None => write!(
                f,
                ": is the run id right, and has the run started (and not ended)?"
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_root_is_under_xdg_runtime_dir_when_it_is_absolute_else_in_tmp_by_uid() {
        assert_eq!(
            RuntimeRoot::locate(Some("/run/user/1000"), 1000),
            Path::new("/run/user/1000/encircle")
        );
        assert_eq!(
            RuntimeRoot::locate(None, 1000),
            Path::new("/tmp/encircle-1000")
        );
        assert_eq!(
            RuntimeRoot::locate(Some(""), 7),
            Path::new("/tmp/encircle-7")
        );
        assert_eq!(
            RuntimeRoot::locate(Some("relative/dir"), 7),
            Path::new("/tmp/encircle-7")
        );
    }

    #[test]
    fn a_domain_id_is_twelve_hex_digits_of_the_user_and_the_key() {
        // FNV-1a-64 of "1000:r1", low 48 bits.
        let id = domain_id_of(1000, "r1");
        assert!(is_domain_id(&id), "{id}");
        assert_ne!(id, domain_id_of(1001, "r1"), "users differ");
        assert_ne!(id, domain_id_of(1000, "r2"), "keys differ");
        assert_ne!(id, domain_id_of(1000, "r1.far"), "the far side differs");
        assert_eq!(id, format!("{:012x}", fnv1a_48(b"1000:r1")));
        assert!(!is_domain_id("0123456789AB"));
        assert!(!is_domain_id("0123456789a"));
    }

    #[test]
    fn fnv1a_48_is_the_low_48_bits_of_the_standard_64_bit_fnv1a() {
        // The reference vectors of FNV-1a 64: "" → cbf29ce484222325, "a" → af63dc4c8601ec8c.
        assert_eq!(fnv1a_48(b""), 0x9ce4_8422_2325);
        assert_eq!(fnv1a_48(b"a"), 0xdc4c_8601_ec8c);
    }

    #[test]
    fn a_runs_files_are_under_its_domain_directory() {
        let d = RunDir::new("r1");
        let root = RuntimeRoot::path();
        assert_eq!(d.root(), root.join(domain_id("r1")));
        assert_eq!(d.iceoryx2_root(), format!("{}/", d.root().display()));
        assert_eq!(d.scenario(), d.root().join("scenario.toml"));
        assert_eq!(d.plant_epoch(), d.root().join("plant.epoch"));
        assert_ne!(RunDir::new("r1.far").root(), d.root());
        assert_eq!(d.root().parent(), Some(RunDir::all_runs()));
    }

    #[test]
    fn the_longest_socket_path_fits_under_the_longest_root() {
        let root = format!("/{}/", "r".repeat(MAX_ROOT_LEN - 2));
        let socket = format!(
            "{root}{}/iox2_e{}_{}.event",
            "a".repeat(12),
            "b".repeat(12),
            "9".repeat(30)
        );
        assert_eq!(root.len(), MAX_ROOT_LEN);
        assert_eq!(socket.len(), 107);
    }
}
