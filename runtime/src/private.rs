//! The user's private files: directories only the caller can enter, checked before use, and
//! removal that never follows a symbolic link and never touches what another user owns.
//!
//! Every run lives under one directory per user ([`RuntimeRoot`](crate::paths::RuntimeRoot)),
//! the way tmux keeps `/tmp/tmux-<uid>`: created with mode 0700, and refused unless it is a real
//! directory (not a link), owned by the caller and not writable by group or others, in a parent
//! that nobody else can rename it out of. The same checks apply to each run's directory inside
//! it. Removal works relative to directories it opened itself (`openat`, `unlinkat`,
//! `O_NOFOLLOW`), so a link planted where a run's directory should be is reported and left
//! alone, and so is every file that is not the caller's (root can remove anything, so ownership
//! is checked rather than left to the kernel). docs/ARCHITECTURE.md §2.7 states who can open
//! what.
//!
//! The decisions are the pure functions [`judge_dir`] and [`judge_parent`]; the rest gathers
//! their inputs and acts.

use std::ffi::{CStr, CString, OsStr};
use std::fmt;
use std::os::fd::{AsRawFd, RawFd};
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};

use nix::dir::Dir;
use nix::errno::Errno;
use nix::fcntl::{AtFlags, OFlag};
use nix::sys::stat::{fchmod, fstat, fstatat, mkdirat, FileStat, Mode, SFlag};
use nix::unistd::{unlinkat, Uid, UnlinkatFlags, User};

/// The mode a private directory is created with.
pub const PRIVATE_MODE: u32 = 0o700;

/// The effective user id of this process: whose files it may use and remove.
pub fn euid() -> u32 {
    nix::unistd::geteuid().as_raw()
}

/// A user's name, or `uid N` when the user database has none.
pub fn user_name(uid: u32) -> String {
    match User::from_uid(Uid::from_raw(uid)) {
        Ok(Some(u)) => format!("{} (uid {uid})", u.name),
        _ => format!("uid {uid}"),
    }
}

/// What a directory's metadata says, for [`judge_dir`] and [`judge_parent`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DirFacts {
    pub kind: Kind,
    pub owner: u32,
    /// The permission bits, with set-id and sticky bits (`st_mode & 0o7777`).
    pub mode: u32,
}

/// The kind of a directory entry, as `lstat` sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Dir,
    Symlink,
    File,
    Other,
}

impl DirFacts {
    fn of(st: &FileStat) -> Self {
        let fmt = SFlag::from_bits_truncate(st.st_mode & SFlag::S_IFMT.bits());
        let kind = match fmt {
            SFlag::S_IFDIR => Kind::Dir,
            SFlag::S_IFLNK => Kind::Symlink,
            SFlag::S_IFREG => Kind::File,
            _ => Kind::Other,
        };
        Self {
            kind,
            owner: st.st_uid,
            mode: st.st_mode & 0o7777,
        }
    }
}

/// Why a directory may not be used. Each names the path and what to do.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refusal {
    /// It is a symbolic link: someone may have planted it to point a run at other files.
    Symlink,
    /// It is not a directory at all.
    NotADirectory,
    /// Another user owns it: they could read, replace or remove the run's files.
    Foreign { owner: u32 },
    /// Group or others may write to it: they could replace the run's files.
    Writable,
}

/// Whether the directory described by `facts` is private to `uid`: a real directory of its own
/// that nobody else may write to. Read and search bits for others are not refused here: the
/// caller, as owner, takes them away ([`ensure_private`]).
pub fn judge_dir(facts: DirFacts, uid: u32) -> Result<(), Refusal> {
    match facts.kind {
        Kind::Symlink => return Err(Refusal::Symlink),
        Kind::Dir => {}
        _ => return Err(Refusal::NotADirectory),
    }
    if facts.owner != uid {
        return Err(Refusal::Foreign { owner: facts.owner });
    }
    if facts.mode & 0o022 != 0 {
        return Err(Refusal::Writable);
    }
    Ok(())
}

/// Whether a private directory may live in the parent described by `facts`: nobody but `uid`
/// and root may rename entries in it. A parent writable by others is safe only with the sticky
/// bit (as `/tmp` has), which lets only an entry's owner rename or remove it.
pub fn judge_parent(facts: DirFacts, uid: u32) -> Result<(), Refusal> {
    if facts.kind != Kind::Dir {
        return Err(Refusal::NotADirectory);
    }
    if facts.owner != uid && facts.owner != 0 {
        return Err(Refusal::Foreign { owner: facts.owner });
    }
    let sticky = facts.mode & 0o1000 != 0;
    if facts.mode & 0o022 != 0 && !sticky {
        return Err(Refusal::Writable);
    }
    Ok(())
}

/// A directory that may not be used, or could not be made: the error of every process that
/// would create or join a run there.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UnsafeDir {
    pub path: PathBuf,
    /// What was wrong, or `None` when the OS refused (`io` says how).
    pub refusal: Option<Refusal>,
    /// The directory's owner and mode, where it exists.
    pub facts: Option<DirFacts>,
    pub io: Option<String>,
    /// Whether the path is the parent of the directory Encircle wanted to use.
    pub parent: bool,
}

impl fmt::Display for UnsafeDir {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let p = self.path.display();
        let what = if self.parent {
            "the parent of Encircle's runtime directory"
        } else {
            "Encircle's runtime directory"
        };
        let seen = self.facts.map_or(String::new(), |s| {
            format!(" (owner {}, mode {:04o})", user_name(s.owner), s.mode)
        });
        let me = user_name(euid());
        match &self.refusal {
            None => write!(
                f,
                "cannot use {p}, {what}: {}; it must be a directory that only {me} can enter \
                 (docs/ARCHITECTURE.md §2.7)",
                self.io.as_deref().unwrap_or("refused")
            ),
            Some(Refusal::Symlink) => write!(
                f,
                "refusing {p}{seen}, {what}: it is a symbolic link, which someone may have \
                 planted to turn a run against your files; remove the link (`rm {p}`) and run \
                 again"
            ),
            Some(Refusal::NotADirectory) => write!(
                f,
                "refusing {p}{seen}, {what}: it is not a directory; move it away and run again"
            ),
            Some(Refusal::Foreign { .. }) if self.parent => write!(
                f,
                "refusing {p}{seen}, {what}: another user could replace Encircle's files in it; \
                 set XDG_RUNTIME_DIR to a directory of your own"
            ),
            Some(Refusal::Foreign { owner }) => write!(
                f,
                "refusing {p}{seen}, {what}: it belongs to {}, not to this process's user \
                 {me}, and its owner could read or replace the run's files; have it removed (it \
                 is theirs, or root's, to remove) or set XDG_RUNTIME_DIR to a directory of your \
                 own",
                user_name(*owner)
            ),
            Some(Refusal::Writable) if self.parent => write!(
                f,
                "refusing {p}{seen}, {what}: others may write to it and it has no sticky bit, \
                 so they could rename Encircle's directory away; set XDG_RUNTIME_DIR to a \
                 directory of your own"
            ),
            Some(Refusal::Writable) => write!(
                f,
                "refusing {p}{seen}, {what}: group or others may write to it and could replace \
                 the run's files; `chmod 700 {p}` if it is yours and its contents are, or remove \
                 it and run again"
            ),
        }
    }
}

impl std::error::Error for UnsafeDir {}

fn c_name(name: &OsStr) -> CString {
    // A name from a directory listing or a path component has no NUL byte; one that had would
    // be refused by every call below, so an empty name (which they refuse too) stands in.
    CString::new(name.as_bytes()).unwrap_or_default()
}

/// Whether [`ensure_private`] made the directory or found it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Made {
    Created,
    Existing,
}

/// A private directory, open: its checks passed, and every later operation is relative to it.
pub struct PrivateDir {
    dir: Dir,
    path: PathBuf,
}

impl PrivateDir {
    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn fd(&self) -> RawFd {
        self.dir.as_raw_fd()
    }

    /// Creates (mode 0700) or opens the directory `name` inside this one, checked like this one.
    pub fn ensure_child(&self, name: &str) -> Result<(PrivateDir, Made), UnsafeDir> {
        ensure_at(Some(self.fd()), &self.path.join(name), OsStr::new(name))
    }

    /// Opens the existing directory `name` inside this one, checked; `Ok(None)` when there is
    /// none.
    pub fn open_child(&self, name: &str) -> Result<Option<PrivateDir>, UnsafeDir> {
        let path = self.path.join(name);
        match open_checked(Some(self.fd()), &path, &c_name(OsStr::new(name))) {
            Err(e) if e.io.as_deref() == Some(Errno::ENOENT.desc()) => Ok(None),
            other => other.map(Some),
        }
    }

    /// Every entry of the directory (but `.` and `..`): its name and what `lstat` says.
    pub fn entries(&mut self) -> Vec<(String, Option<DirFacts>)> {
        let fd = self.fd();
        let names: Vec<CString> = (self.dir.iter().flatten())
            .map(|e| e.file_name().to_owned())
            .filter(|n| n.as_bytes() != b"." && n.as_bytes() != b"..")
            .collect();
        names
            .into_iter()
            .map(|n| {
                let facts = fstatat(Some(fd), n.as_c_str(), AtFlags::AT_SYMLINK_NOFOLLOW)
                    .ok()
                    .map(|st| DirFacts::of(&st));
                (n.to_string_lossy().into_owned(), facts)
            })
            .collect()
    }
}

/// Creates the private directory `path` (mode 0700), or opens it if it exists, and checks it
/// and its parent ([`judge_dir`], [`judge_parent`]). A directory of the caller's that others
/// may read or enter is made 0700.
pub fn ensure_private(path: &Path) -> Result<(PrivateDir, Made), UnsafeDir> {
    let parent = path.parent().unwrap_or(Path::new("/"));
    check_parent(parent)?;
    let name = path.file_name().unwrap_or(OsStr::new(""));
    let parent_dir = Dir::open(
        parent,
        OFlag::O_DIRECTORY | OFlag::O_CLOEXEC | OFlag::O_RDONLY,
        Mode::empty(),
    )
    .map_err(|e| io_error(parent, e, true))?;
    ensure_at(Some(parent_dir.as_raw_fd()), path, name)
}

fn check_parent(parent: &Path) -> Result<(), UnsafeDir> {
    // The parent is followed if it is a link (`/tmp` may be one): what matters is the directory
    // it leads to.
    let st = nix::sys::stat::stat(parent).map_err(|e| io_error(parent, e, true))?;
    let facts = DirFacts::of(&st);
    judge_parent(facts, euid()).map_err(|r| UnsafeDir {
        path: parent.into(),
        refusal: Some(r),
        facts: Some(facts),
        io: None,
        parent: true,
    })
}

fn ensure_at(
    dirfd: Option<RawFd>,
    path: &Path,
    name: &OsStr,
) -> Result<(PrivateDir, Made), UnsafeDir> {
    let c = c_name(name);
    let made = match mkdirat(dirfd, c.as_c_str(), Mode::from_bits_truncate(PRIVATE_MODE)) {
        Ok(()) => Made::Created,
        Err(Errno::EEXIST) => Made::Existing,
        Err(e) => return Err(io_error(path, e, false)),
    };
    Ok((open_checked(dirfd, path, &c)?, made))
}

/// Opens `name` without following a link, and checks what it opened (not what a path names,
/// which could change between a check and its use).
fn open_checked(dirfd: Option<RawFd>, path: &Path, name: &CStr) -> Result<PrivateDir, UnsafeDir> {
    let flags = OFlag::O_DIRECTORY | OFlag::O_NOFOLLOW | OFlag::O_CLOEXEC | OFlag::O_RDONLY;
    let dir = match Dir::openat(dirfd, name, flags, Mode::empty()) {
        Ok(d) => d,
        // O_NOFOLLOW on a link fails with ELOOP; O_DIRECTORY on a file with ENOTDIR.
        Err(Errno::ELOOP | Errno::ENOTDIR) => {
            let facts = fstatat(dirfd, name, AtFlags::AT_SYMLINK_NOFOLLOW)
                .ok()
                .map(|st| DirFacts::of(&st));
            let refusal = match facts.map(|f| f.kind) {
                Some(Kind::Symlink) => Refusal::Symlink,
                _ => Refusal::NotADirectory,
            };
            return Err(UnsafeDir {
                path: path.into(),
                refusal: Some(refusal),
                facts,
                io: None,
                parent: false,
            });
        }
        Err(e) => return Err(io_error(path, e, false)),
    };
    let st = fstat(dir.as_raw_fd()).map_err(|e| io_error(path, e, false))?;
    let facts = DirFacts::of(&st);
    judge_dir(facts, euid()).map_err(|r| UnsafeDir {
        path: path.into(),
        refusal: Some(r),
        facts: Some(facts),
        io: None,
        parent: false,
    })?;
    if facts.mode & 0o077 != 0 {
        fchmod(dir.as_raw_fd(), Mode::from_bits_truncate(PRIVATE_MODE))
            .map_err(|e| io_error(path, e, false))?;
    }
    Ok(PrivateDir {
        dir,
        path: path.into(),
    })
}

fn io_error(path: &Path, e: Errno, parent: bool) -> UnsafeDir {
    UnsafeDir {
        path: path.into(),
        refusal: None,
        facts: None,
        io: Some(e.desc().into()),
        parent,
    }
}

/// Something a removal found and left alone, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LeftAlone {
    pub path: PathBuf,
    pub why: String,
}

/// What a removal did: the files it removed (directories not counted), their bytes, and what it
/// left alone.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Removal {
    pub files: u64,
    pub bytes: u64,
    pub left: Vec<LeftAlone>,
}

impl Removal {
    fn leave(&mut self, path: PathBuf, why: impl Into<String>) {
        self.left.push(LeftAlone {
            path,
            why: why.into(),
        });
    }

    pub fn absorb(&mut self, other: Removal) {
        self.files += other.files;
        self.bytes += other.bytes;
        self.left.extend(other.left);
    }
}

/// Removes the entry `name` of the open directory `parent` (whose path is `at`) and, if it is a
/// directory, everything in it: only what the caller owns, never through a link. A link is
/// unlinked only inside a directory being removed, where only the caller could have made it;
/// at the top it is what a planted link looks like, and it is left alone.
pub fn remove_tree(parent: &PrivateDir, name: &str) -> Removal {
    let mut out = Removal::default();
    remove_at(
        parent.fd(),
        &parent.path.join(name),
        &c_name(OsStr::new(name)),
        true,
        &mut out,
    );
    out
}

fn remove_at(dirfd: RawFd, path: &Path, name: &CStr, top: bool, out: &mut Removal) {
    let st = match fstatat(Some(dirfd), name, AtFlags::AT_SYMLINK_NOFOLLOW) {
        Ok(st) => st,
        Err(Errno::ENOENT) => return,
        Err(e) => return out.leave(path.into(), format!("cannot be read: {}", e.desc())),
    };
    let facts = DirFacts::of(&st);
    if facts.owner != euid() {
        let who = user_name(facts.owner);
        return out.leave(path.into(), format!("it belongs to {who}"));
    }
    match facts.kind {
        Kind::Symlink if top => out.leave(path.into(), "it is a symbolic link"),
        Kind::Dir => remove_dir_at(dirfd, path, name, out),
        _ => match unlinkat(Some(dirfd), name, UnlinkatFlags::NoRemoveDir) {
            Ok(()) | Err(Errno::ENOENT) => {
                out.files += 1;
                out.bytes += u64::try_from(st.st_size).unwrap_or(0);
            }
            Err(e) => out.leave(path.into(), format!("cannot be removed: {}", e.desc())),
        },
    }
}

fn remove_dir_at(dirfd: RawFd, path: &Path, name: &CStr, out: &mut Removal) {
    let flags = OFlag::O_DIRECTORY | OFlag::O_NOFOLLOW | OFlag::O_CLOEXEC | OFlag::O_RDONLY;
    let mut dir = match Dir::openat(Some(dirfd), name, flags, Mode::empty()) {
        Ok(d) => d,
        Err(Errno::ENOENT) => return,
        Err(e) => return out.leave(path.into(), format!("cannot be opened: {}", e.desc())),
    };
    let names: Vec<CString> = (dir.iter().flatten())
        .map(|e| e.file_name().to_owned())
        .filter(|n| n.as_bytes() != b"." && n.as_bytes() != b"..")
        .collect();
    let fd = dir.as_raw_fd();
    for n in &names {
        let child = path.join(OsStr::from_bytes(n.as_bytes()));
        remove_at(fd, &child, n, false, out);
    }
    drop(dir);
    match unlinkat(Some(dirfd), name, UnlinkatFlags::RemoveDir) {
        Ok(()) | Err(Errno::ENOENT) => {}
        // What it still holds was left alone, and is reported already.
        Err(Errno::ENOTEMPTY | Errno::EEXIST) => {}
        Err(e) => out.leave(path.into(), format!("cannot be removed: {}", e.desc())),
    }
}

/// Removes the regular files of `dir` (a system directory such as `/dev/shm`) whose names start
/// with `prefix` and that the caller owns; every other match is left alone and reported.
pub fn remove_prefixed(dir: &Path, prefix: &str) -> Removal {
    let mut out = Removal::default();
    let flags = OFlag::O_DIRECTORY | OFlag::O_CLOEXEC | OFlag::O_RDONLY;
    let Ok(mut d) = Dir::open(dir, flags, Mode::empty()) else {
        return out;
    };
    let names: Vec<CString> = (d.iter().flatten())
        .map(|e| e.file_name().to_owned())
        .filter(|n| n.as_bytes().starts_with(prefix.as_bytes()))
        .collect();
    let fd = d.as_raw_fd();
    for n in &names {
        let path = dir.join(OsStr::from_bytes(n.as_bytes()));
        let Ok(st) = fstatat(Some(fd), n.as_c_str(), AtFlags::AT_SYMLINK_NOFOLLOW) else {
            continue;
        };
        let facts = DirFacts::of(&st);
        if facts.owner != euid() {
            out.leave(path, format!("it belongs to {}", user_name(facts.owner)));
        } else if facts.kind != Kind::File {
            out.leave(path, "it is not a regular file");
        } else if unlinkat(Some(fd), n.as_c_str(), UnlinkatFlags::NoRemoveDir).is_ok() {
            out.files += 1;
            out.bytes += u64::try_from(st.st_size).unwrap_or(0);
        }
    }
    out
}

/// The regular files of `dir` whose names start with `prefix`: name, owner, size and
/// modification time (s since the epoch), as `lstat` sees them.
pub fn list_prefixed(dir: &Path, prefix: &str) -> Vec<(String, u32, u64, i64)> {
    let flags = OFlag::O_DIRECTORY | OFlag::O_CLOEXEC | OFlag::O_RDONLY;
    let Ok(mut d) = Dir::open(dir, flags, Mode::empty()) else {
        return Vec::new();
    };
    let names: Vec<CString> = (d.iter().flatten())
        .map(|e| e.file_name().to_owned())
        .filter(|n| n.as_bytes().starts_with(prefix.as_bytes()))
        .collect();
    let fd = d.as_raw_fd();
    names
        .into_iter()
        .filter_map(|n| {
            let st = fstatat(Some(fd), n.as_c_str(), AtFlags::AT_SYMLINK_NOFOLLOW).ok()?;
            (DirFacts::of(&st).kind == Kind::File).then(|| {
                let size = u64::try_from(st.st_size).unwrap_or(0);
                (
                    n.to_string_lossy().into_owned(),
                    st.st_uid,
                    size,
                    st.st_mtime,
                )
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const ME: u32 = 1000;

    fn facts(kind: Kind, owner: u32, mode: u32) -> DirFacts {
        DirFacts { kind, owner, mode }
    }

    #[test]
    fn only_a_real_directory_of_ones_own_that_nobody_else_writes_is_private() {
        assert_eq!(judge_dir(facts(Kind::Dir, ME, 0o700), ME), Ok(()));
        assert_eq!(judge_dir(facts(Kind::Dir, ME, 0o755), ME), Ok(()));
        assert_eq!(
            judge_dir(facts(Kind::Symlink, ME, 0o777), ME),
            Err(Refusal::Symlink)
        );
        assert_eq!(
            judge_dir(facts(Kind::File, ME, 0o600), ME),
            Err(Refusal::NotADirectory)
        );
        assert_eq!(
            judge_dir(facts(Kind::Dir, 1001, 0o700), ME),
            Err(Refusal::Foreign { owner: 1001 })
        );
        assert_eq!(
            judge_dir(facts(Kind::Dir, 0, 0o700), ME),
            Err(Refusal::Foreign { owner: 0 })
        );
        assert_eq!(
            judge_dir(facts(Kind::Dir, ME, 0o770), ME),
            Err(Refusal::Writable)
        );
        assert_eq!(
            judge_dir(facts(Kind::Dir, ME, 0o702), ME),
            Err(Refusal::Writable)
        );
        assert_eq!(
            judge_dir(facts(Kind::Dir, ME, 0o1777), ME),
            Err(Refusal::Writable)
        );
    }

    #[test]
    fn a_parent_is_safe_when_only_its_owner_or_root_can_rename_in_it() {
        assert_eq!(judge_parent(facts(Kind::Dir, 0, 0o1777), ME), Ok(()));
        assert_eq!(judge_parent(facts(Kind::Dir, ME, 0o700), ME), Ok(()));
        assert_eq!(judge_parent(facts(Kind::Dir, 0, 0o755), ME), Ok(()));
        assert_eq!(
            judge_parent(facts(Kind::Dir, 0, 0o777), ME),
            Err(Refusal::Writable)
        );
        assert_eq!(
            judge_parent(facts(Kind::Dir, 1001, 0o1777), ME),
            Err(Refusal::Foreign { owner: 1001 })
        );
    }

    fn scratch(tag: &str) -> PathBuf {
        let p = std::env::temp_dir().join(format!("encircle-private-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        p
    }

    #[test]
    fn a_private_directory_is_made_0700_and_a_readable_one_of_ones_own_is_tightened() {
        use std::os::unix::fs::PermissionsExt;
        let p = scratch("mode");
        let (_, made) = ensure_private(&p).unwrap();
        assert_eq!(made, Made::Created);
        let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o7777;
        assert_eq!(mode(&p), 0o700);
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o755)).unwrap();
        let (_, made) = ensure_private(&p).unwrap();
        assert_eq!(made, Made::Existing);
        assert_eq!(mode(&p), 0o700);
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = ensure_private(&p).err().unwrap();
        assert_eq!(e.refusal, Some(Refusal::Writable));
        assert!(e.to_string().contains("mode 0777"), "{e}");
        std::fs::remove_dir_all(&p).unwrap();
    }

    #[test]
    fn a_link_where_a_private_directory_should_be_is_refused_and_never_removed_through() {
        let p = scratch("link");
        let victim = scratch("victim");
        std::fs::create_dir_all(&victim).unwrap();
        std::fs::write(victim.join("precious"), b"keep").unwrap();
        std::os::unix::fs::symlink(&victim, &p).unwrap();
        let e = ensure_private(&p).err().unwrap();
        assert_eq!(e.refusal, Some(Refusal::Symlink));
        assert!(e.to_string().contains("symbolic link"), "{e}");
        // Removing the link's name from its parent leaves the link (top level) and its target.
        let (parent, _) = ensure_private(&scratch("parent")).unwrap();
        std::os::unix::fs::symlink(&victim, parent.path().join("run")).unwrap();
        let r = remove_tree(&parent, "run");
        assert_eq!(r.files, 0);
        assert_eq!(r.left.len(), 1, "{r:?}");
        assert!(victim.join("precious").exists());
        std::fs::remove_file(&p).unwrap();
        std::fs::remove_dir_all(parent.path()).unwrap();
        std::fs::remove_dir_all(&victim).unwrap();
    }

    #[test]
    fn a_tree_is_removed_without_following_the_links_inside_it() {
        let (root, _) = ensure_private(&scratch("tree")).unwrap();
        let victim = scratch("victim2");
        std::fs::create_dir_all(&victim).unwrap();
        std::fs::write(victim.join("precious"), b"keep").unwrap();
        let (run, _) = root.ensure_child("run").unwrap();
        std::fs::create_dir_all(run.path().join("nodes/a")).unwrap();
        std::fs::write(run.path().join("nodes/a/x"), b"12345").unwrap();
        std::fs::write(run.path().join("scenario.toml"), b"abc").unwrap();
        std::os::unix::fs::symlink(&victim, run.path().join("inner-link")).unwrap();
        let r = remove_tree(&root, "run");
        assert_eq!(
            (r.files, r.bytes),
            (3, 8 + victim.as_os_str().len() as u64),
            "{r:?}"
        );
        assert!(r.left.is_empty(), "{r:?}");
        assert!(!run.path().exists());
        assert!(victim.join("precious").exists());
        std::fs::remove_dir_all(root.path()).unwrap();
        std::fs::remove_dir_all(&victim).unwrap();
    }
}
