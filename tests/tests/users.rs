//! Two users on one host (docs/ARCHITECTURE.md §2.7): each user's runs live in a runtime root
//! only that user can enter, a planted link or a foreign, world-writable root turns no run
//! against its user, two users run at once (even with one run id) and each `encircle clean` sees
//! only its own runs, and a bench started as the wrong user is told so.
//!
//! The tests start processes as two local users, `encircle-t1` and `encircle-t2` (made with
//! `useradd` when missing), which needs root; CI runs as root. They share those users' runtime
//! roots, so they take turns (one lock).

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use encircle_runtime::contract::prefix_of_id;
use encircle_runtime::paths::domain_id_of;
use encircle_tests::{
    bench_python, encircle_bin, output_within, processes_with, py_command, read_record, text,
};

const LIMIT: Duration = Duration::from_secs(120);
static TURN: Mutex<()> = Mutex::new(());

/// A local user of the tests.
#[derive(Clone)]
struct User {
    name: &'static str,
    uid: u32,
    gid: u32,
}

impl User {
    /// The user `name`, made (system user, no home, no login) if it does not exist.
    fn get(name: &'static str) -> Self {
        // SAFETY: geteuid has no preconditions and cannot fail.
        let root = unsafe { libc::geteuid() } == 0;
        assert!(
            root,
            "these tests start processes as two other local users, which needs root: run them as \
             root (`sudo -E env PATH=$PATH cargo test --release -p encircle-tests --test users`), \
             as CI does"
        );
        if id(name, "-u").is_none() {
            let out = Command::new("useradd")
                .args([
                    "--system",
                    "--no-create-home",
                    "--shell",
                    "/usr/sbin/nologin",
                    name,
                ])
                .output()
                .expect("useradd (from Debian's passwd package) runs");
            assert!(out.status.success(), "useradd {name}: {}", text(&out));
        }
        Self {
            name,
            uid: id(name, "-u").expect("uid"),
            gid: id(name, "-g").expect("gid"),
        }
    }

    /// The user's runtime root without `$XDG_RUNTIME_DIR` (which the tests clear).
    fn root(&self) -> PathBuf {
        PathBuf::from(format!("/tmp/encircle-{}", self.uid))
    }

    /// `program ARGS` as this user, in a clean environment.
    fn command(&self, program: impl AsRef<std::ffi::OsStr>, args: &[&str]) -> Command {
        let mut c = Command::new(program);
        c.args(args)
            .env_clear()
            .env("PATH", "/usr/local/bin:/usr/bin:/bin")
            .env("HOME", "/tmp")
            .env("RUST_LOG", "warn")
            .uid(self.uid)
            .gid(self.gid)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        c
    }

    /// The prefix of this user's domain `key` in `/dev/shm`.
    fn prefix(&self, key: &str) -> String {
        prefix_of_id(&domain_id_of(self.uid, key))
    }

    /// Files of this user's domain `key` left in `/dev/shm`.
    fn shm_files(&self, key: &str) -> usize {
        let prefix = self.prefix(key);
        (std::fs::read_dir("/dev/shm").expect("/dev/shm").flatten())
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .count()
    }
}

fn id(name: &str, what: &str) -> Option<u32> {
    let out = Command::new("id").args([what, name]).output().ok()?;
    String::from_utf8_lossy(&out.stdout).trim().parse().ok()
}

/// A folder of the test's (the `encircle` binary, linked in where both users can run it, and a
/// folder per user), removed on drop with the users' runtime roots.
struct Site {
    dir: PathBuf,
    users: Vec<User>,
}

impl Site {
    fn new(tag: &str, users: &[&User]) -> Self {
        let dir = PathBuf::from(format!("/tmp/encircle-users-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o755)).unwrap();
        let bin = dir.join("encircle");
        if std::fs::hard_link(encircle_bin(), &bin).is_err() {
            std::fs::copy(encircle_bin(), &bin).unwrap();
        }
        for u in users {
            let home = dir.join(u.name);
            std::fs::create_dir(&home).unwrap();
            std::os::unix::fs::chown(&home, Some(u.uid), Some(u.gid)).unwrap();
            std::fs::set_permissions(&home, std::fs::Permissions::from_mode(0o700)).unwrap();
            let _ = std::fs::remove_dir_all(u.root());
            let _ = std::fs::remove_file(u.root());
        }
        Self {
            dir,
            users: users.iter().map(|u| (*u).clone()).collect(),
        }
    }

    fn bin(&self) -> PathBuf {
        self.dir.join("encircle")
    }

    fn home(&self, u: &User) -> PathBuf {
        self.dir.join(u.name)
    }

    /// `encircle ARGS` as user `u`, to the end.
    fn encircle(&self, u: &User, args: &[&str]) -> Output {
        finish(self.spawn(u, args), LIMIT)
    }

    /// `encircle ARGS` as user `u`, started in its folder (where `runs/` goes).
    fn spawn(&self, u: &User, args: &[&str]) -> Child {
        (u.command(self.bin(), args).current_dir(self.home(u)))
            .spawn()
            .expect("start encircle")
    }
}

impl Drop for Site {
    fn drop(&mut self) {
        for u in &self.users {
            // The users' own processes are over; what they left is removed as root.
            let _ = Command::new("pkill").args(["-KILL", "-u", u.name]).status();
            let _ = std::fs::remove_file(u.root());
            let _ = std::fs::remove_dir_all(u.root());
            for e in std::fs::read_dir("/dev/shm")
                .into_iter()
                .flatten()
                .flatten()
            {
                let owned = e.metadata().is_ok_and(|m| m.uid() == u.uid);
                if owned && e.file_name().to_string_lossy().starts_with("iox2_e") {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

/// Waits for `child` at most `limit`, reading its output; kills it past that.
fn finish(child: Child, limit: Duration) -> Output {
    let pid = child.id();
    output_within(child, limit, &format!("process {pid}"))
}

/// Every file under `dir` with its contents: what must survive an attack untouched.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out: Vec<_> = (std::fs::read_dir(dir).unwrap().flatten())
        .map(|e| (e.path(), std::fs::read(e.path()).unwrap_or_default()))
        .collect();
    out.sort();
    out
}

/// A folder of the victim's with files it must keep.
fn precious(site: &Site, victim: &User) -> PathBuf {
    let dir = site.home(victim).join("precious");
    std::fs::create_dir(&dir).unwrap();
    for (name, body) in [
        ("notes.txt", "flight log\n"),
        ("calibration.toml", "k = 1\n"),
    ] {
        std::fs::write(dir.join(name), body).unwrap();
    }
    let _ = Command::new("chown")
        .args(["-R", &format!("{}:{}", victim.uid, victim.gid)])
        .arg(&dir)
        .status();
    dir
}

/// As `u`: `sh -c SCRIPT`, which must succeed.
fn shell(u: &User, script: &str) {
    let out = finish(u.command("sh", &["-c", script]).spawn().unwrap(), LIMIT);
    assert!(out.status.success(), "{script}: {}", text(&out));
}

#[test]
fn a_link_planted_as_the_victims_runtime_root_is_refused_and_nothing_of_the_victims_is_removed() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let (victim, other) = (User::get("encircle-t1"), User::get("encircle-t2"));
    let site = Site::new("link", &[&victim, &other]);
    let keep = precious(&site, &victim);
    let before = snapshot(&keep);
    // Before the victim ever runs, the other user plants its runtime root as a link to the
    // victim's folder (the victim's next run id does not even matter).
    let root = victim.root();
    shell(
        &other,
        &format!("ln -s {} {}", keep.display(), root.display()),
    );
    let record = site.home(&victim).join("run.mcap");
    let out = site.encircle(
        &victim,
        &[
            "run",
            "--duration",
            "2",
            "--run-id",
            "x1",
            "--record",
            record.to_str().unwrap(),
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success(),
        "a run through a planted link: {}",
        text(&out)
    );
    assert!(
        err.contains(&format!("refusing {}", root.display())) && err.contains("symbolic link"),
        "{err}"
    );
    assert!(
        err.contains("encircle-t2"),
        "the link's owner is named: {err}"
    );
    assert_eq!(snapshot(&keep), before, "the victim's files are untouched");
    assert!(
        std::fs::symlink_metadata(&root).unwrap().is_symlink(),
        "the link is left alone"
    );
}

#[test]
fn a_foreign_world_writable_runtime_root_is_refused_with_its_owner_and_mode() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let (victim, other) = (User::get("encircle-t1"), User::get("encircle-t2"));
    let site = Site::new("foreign", &[&victim, &other]);
    let keep = precious(&site, &victim);
    let before = snapshot(&keep);
    let root = victim.root();
    // The other user makes the victim's root, world-writable, and in it a link named as the
    // victim's next run's directory.
    let run_dir = root.join(domain_id_of(victim.uid, "x2"));
    shell(
        &other,
        &format!(
            "mkdir -m 777 {r} && chmod 777 {r} && ln -s {k} {d}",
            r = root.display(),
            k = keep.display(),
            d = run_dir.display()
        ),
    );
    let out = site.encircle(&victim, &["run", "--duration", "2", "--run-id", "x2"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{}", text(&out));
    assert!(
        err.contains(&format!("refusing {}", root.display()))
            && err.contains("encircle-t2")
            && err.contains("mode 0777"),
        "the path, its owner and mode are named: {err}"
    );
    assert!(err.contains("XDG_RUNTIME_DIR"), "and what to do: {err}");
    // Nor does `encircle clean` touch it.
    let out = site.encircle(&victim, &["clean"]);
    assert!(
        !out.status.success() || text(&out).contains("nothing"),
        "{}",
        text(&out)
    );
    assert_eq!(snapshot(&keep), before, "the victim's files are untouched");
    assert!(std::fs::symlink_metadata(&run_dir).unwrap().is_symlink());
}

#[test]
fn a_link_in_the_victims_own_root_is_refused_reported_by_clean_and_left_alone() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let victim = User::get("encircle-t1");
    let site = Site::new("inner", &[&victim]);
    let keep = precious(&site, &victim);
    let before = snapshot(&keep);
    // The victim's root, made by Encircle (mode 0700, its own): only root could plant in it.
    let out = site.encircle(&victim, &["clean", "--dry-run"]);
    assert!(out.status.success(), "{}", text(&out));
    let mode = std::fs::metadata(victim.root())
        .unwrap()
        .permissions()
        .mode()
        & 0o7777;
    assert_eq!(mode, 0o700);
    let run_dir = victim.root().join(domain_id_of(victim.uid, "x3"));
    std::os::unix::fs::symlink(&keep, &run_dir).unwrap();
    let out = site.encircle(&victim, &["run", "--duration", "2", "--run-id", "x3"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{}", text(&out));
    assert!(
        err.contains(&format!("refusing {}", run_dir.display())) && err.contains("symbolic link"),
        "{err}"
    );
    let out = site.encircle(&victim, &["clean"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        err.contains(&format!("left alone: {}", run_dir.display()))
            && err.contains("symbolic link"),
        "clean reports the link: {err}"
    );
    assert_eq!(snapshot(&keep), before, "the victim's files are untouched");
    assert!(std::fs::symlink_metadata(&run_dir).unwrap().is_symlink());
}

/// Waits until `count` processes of run `id` are up.
fn wait_up(id: &str, count: usize) {
    let until = Instant::now() + Duration::from_secs(30);
    while processes_with(&format!("--domain {id}")).len() < count {
        assert!(Instant::now() < until, "run {id} did not come up");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn two_users_run_at_once_with_one_run_id_and_each_cleans_only_its_own_runs() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let users = [User::get("encircle-t1"), User::get("encircle-t2")];
    let site = Site::new("two", &[&users[0], &users[1]]);
    let record = |u: &User| site.home(u).join("run.mcap");
    let args = |u: &User| {
        let r = record(u).to_string_lossy().into_owned();
        let v = [
            "run",
            "--mode",
            "realtime",
            "--duration",
            "4",
            "--run-id",
            "shared-id",
        ];
        let mut v: Vec<String> = v.iter().map(|s| s.to_string()).collect();
        v.extend(["--record".into(), r, "--quiet".into()]);
        v
    };
    let a_args = args(&users[0]);
    let first = site.spawn(
        &users[0],
        &a_args.iter().map(String::as_str).collect::<Vec<_>>(),
    );
    wait_up("shared-id", 5);
    let b_args = args(&users[1]);
    let second = site.spawn(
        &users[1],
        &b_args.iter().map(String::as_str).collect::<Vec<_>>(),
    );
    for (u, child) in users.iter().zip([first, second]) {
        let out = finish(child, LIMIT);
        assert!(out.status.success(), "{}: {}", u.name, text(&out));
        let data = read_record(&record(u));
        assert!(
            data.summary.is_some(),
            "{}: the record has its summary",
            u.name
        );
        assert_eq!(data.states.len(), 3, "{}", u.name);
        for rows in &data.states {
            let ticks: Vec<u64> = rows.iter().map(|r| r.tick).collect();
            assert_eq!(
                ticks,
                (0..=400).collect::<Vec<u64>>(),
                "{}: every tick",
                u.name
            );
        }
        assert_eq!(u.shm_files("shared-id"), 0, "{}: files left", u.name);
    }
    // A dead run of each (its launcher and children SIGKILLed) is listed by its user's clean only.
    for u in &users {
        let key = format!("dead-{}", u.name);
        let child = site.spawn(
            u,
            &[
                "run",
                "--mode",
                "realtime",
                "--duration",
                "60",
                "--run-id",
                &key,
            ],
        );
        wait_up(&key, 5);
        let _ = Command::new("pkill").args(["-KILL", "-u", u.name]).status();
        let _ = finish(child, LIMIT);
        let until = Instant::now() + Duration::from_secs(10);
        while !processes_with(&format!("--domain {key}")).is_empty() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(50));
        }
        assert!(u.shm_files(&key) > 0, "{key} left its files");
    }
    for (u, other) in [(&users[0], &users[1]), (&users[1], &users[0])] {
        let out = site.encircle(u, &["clean", "--dry-run"]);
        let listed = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(out.status.success(), "{}", text(&out));
        assert!(
            listed.contains(&format!("dead-{}", u.name)),
            "{}: {listed}",
            u.name
        );
        assert!(
            !listed.contains(&format!("dead-{}", other.name)),
            "{}: {listed}",
            u.name
        );
        assert!(listed.contains("total: 1 runs"), "{}: {listed}", u.name);
    }
    for (u, other) in [(&users[0], &users[1]), (&users[1], &users[0])] {
        let out = site.encircle(u, &["clean"]);
        assert!(out.status.success(), "{}", text(&out));
        assert_eq!(
            u.shm_files(&format!("dead-{}", u.name)),
            0,
            "{}'s own run is removed",
            u.name
        );
        if std::ptr::eq(u, &users[0]) {
            let theirs = other.shm_files(&format!("dead-{}", other.name));
            assert!(
                theirs > 0,
                "{}'s clean left {}'s run alone",
                u.name,
                other.name
            );
        }
    }
}

#[test]
fn a_bench_started_as_another_user_than_the_launcher_is_told_so() {
    let _turn = TURN.lock().unwrap_or_else(|e| e.into_inner());
    let (launcher, bench) = (User::get("encircle-t1"), User::get("encircle-t2"));
    let site = Site::new("bench", &[&launcher, &bench]);
    let mut run = site.spawn(
        &launcher,
        &[
            "run",
            "--external-plant",
            "--run-id",
            "bench-x",
            "--set",
            "timing.startup_timeout=30",
        ],
    );
    let until = Instant::now() + Duration::from_secs(30);
    while launcher.shm_files("bench-x") == 0 || processes_with("--domain bench-x").len() < 4 {
        assert!(Instant::now() < until, "the run did not come up");
        std::thread::sleep(Duration::from_millis(50));
    }
    // The bench's plant, as the wrong user.
    let out = site.encircle(&bench, &["plant", "--domain", "bench-x"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(
        err.contains(&format!(
            "a run bench-x of encircle-t1 (uid {}) is up",
            launcher.uid
        )) && err.contains(&format!(
            "this process runs as encircle-t2 (uid {})",
            bench.uid
        )) && err.contains("start this process as that user"),
        "{err}"
    );
    assert!(!err.contains("InternalError"), "{err}");
    // The Python package says the same (here as root, also not the launcher's user).
    {
        let py = bench_python();
        let out = py_command(&py)
            .args(["-c", "import encircle\ntry:\n    encircle.create_node('bench-x', 'plant')\nexcept encircle.NoRun as e:\n    print(e)\n"])
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(
            said.contains("a run bench-x of encircle-t1")
                && said.contains("this process runs as root"),
            "{}",
            text(&out)
        );
    }
    let _ = run.kill();
    let _ = run.wait();
}
