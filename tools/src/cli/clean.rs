//! `encircle clean`: removes the iceoryx2 files (`/dev/shm`) and run directories (in the user's
//! runtime root) of this user's runs whose every process has died, as every process start does
//! (`encircle_runtime::sweep`), and says what it removed. A live run's files are never touched,
//! nor any other user's, nor anything behind a link: those are reported and left alone.

use std::process::ExitCode;

use encircle_runtime::private::LeftAlone;
use encircle_runtime::service::Domain;
use encircle_runtime::sweep::{self, Found, HostLock, Verdict, GRACE};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// List what would be removed, and remove nothing.
    #[arg(long)]
    pub dry_run: bool,
    /// Clean only this run (and the far side of it); refuses when the run is live.
    #[arg(long)]
    pub run_id: Option<String>,
}

pub fn main(args: Args) -> ExitCode {
    // Held to the end: no process creates a node while the domains are judged and removed.
    let _lock = HostLock::take();
    let survey = sweep::survey(GRACE);
    print_left_alone(&survey.odd);
    let (dead, kept): (Vec<Found>, Vec<Found>) =
        (survey.found.into_iter()).partition(|f| f.verdict == Verdict::Dead);
    if let Some(id) = &args.run_id {
        return clean_one(id, dead, &kept, args.dry_run);
    }
    let live = kept.iter().filter(|f| f.verdict == Verdict::Live).count();
    let young = kept.len() - live;
    let left = format!("left alone: {live} live runs, {young} starting");
    if dead.is_empty() {
        println!("nothing to clean ({left})");
        return ExitCode::SUCCESS;
    }
    print_removed(&dead, args.dry_run);
    println!("{left}");
    ExitCode::SUCCESS
}

/// `--run-id ID`: the domains of run `id` (its own and its far side's, with or without their
/// directory).
fn clean_one(id: &str, dead: Vec<Found>, kept: &[Found], dry_run: bool) -> ExitCode {
    let far = Domain::far_key(id);
    let prefixes = [Domain::prefix_for(id), Domain::prefix_for(&far)];
    let of_run = |f: &Found| prefixes.contains(&f.prefix);
    if let Some(f) = kept.iter().find(|f| of_run(f)) {
        let why = match f.verdict {
            Verdict::Live => "is live (a process of it is running): end the run first".to_string(),
            _ => format!(
                "is starting (its directory has no node yet and is younger than {} s): try again",
                GRACE.as_secs()
            ),
        };
        eprintln!("error: run {id} ({}) {why}; nothing removed", f.label());
        return ExitCode::FAILURE;
    }
    let mine: Vec<Found> = dead.into_iter().filter(of_run).collect();
    if mine.is_empty() {
        println!("nothing to clean for run {id}");
        return ExitCode::SUCCESS;
    }
    print_removed(&mine, dry_run);
    ExitCode::SUCCESS
}

/// Removes `dead` (unless `dry_run`), and prints each domain's files and bytes and the totals.
fn print_removed(dead: &[Found], dry_run: bool) {
    println!("{:<44} {:>7} {:>12}", "dead run", "files", "bytes");
    for f in dead {
        let label = match (&f.key, f.dir) {
            (Some(k), _) => k.clone(),
            (None, true) => format!("{} (its directory names no run)", f.id),
            (None, false) => format!("{}* (no directory)", f.prefix),
        };
        println!("{label:<44} {:>7} {:>12}", f.files, f.bytes);
        if !dry_run {
            print_left_alone(&sweep::remove(f).left);
        }
    }
    let files: u64 = dead.iter().map(|f| f.files).sum();
    let bytes: u64 = dead.iter().map(|f| f.bytes).sum();
    println!(
        "total: {} runs, {files} files, {bytes} bytes ({:.1} MiB) {}",
        dead.len(),
        bytes as f64 / (1024.0 * 1024.0),
        if dry_run {
            "would be removed (dry run: nothing removed)"
        } else {
            "removed"
        }
    );
}

/// What the survey or a removal left alone, one line each on stderr.
fn print_left_alone(left: &[LeftAlone]) {
    for l in left {
        eprintln!("left alone: {} ({})", l.path.display(), l.why);
    }
}
