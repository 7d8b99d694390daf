//! What the benchmarks that start whole runs share: the `encircle` binary they start, and the
//! median of their rounds.

use std::path::PathBuf;

/// The `encircle` binary next to this benchmark's own executable (both are built into the same
/// target folder; `ENCIRCLE_BIN` overrides), or an error that says how to build it.
pub fn binary() -> Result<PathBuf, String> {
    if let Some(p) = std::env::var_os("ENCIRCLE_BIN") {
        return Ok(p.into());
    }
    let exe = std::env::current_exe()
        .map_err(|e| format!("cannot find this benchmark's own executable: {e}"))?;
    let bin = exe
        .parent()
        .map(|d| d.join("encircle"))
        .unwrap_or_else(|| PathBuf::from("encircle"));
    if !bin.exists() {
        return Err(format!(
            "{} is missing: this benchmark starts the encircle binary next to its own; build it \
             first (cargo build -p encircle-tools, with the same profile), or set ENCIRCLE_BIN",
            bin.display()
        ));
    }
    Ok(bin)
}

/// What a benchmark of whole runs starts from: the `encircle` binary and a scratch directory of
/// its own (`<tmp>/encircle-bench-<tag>-<pid>`), or the exit status after saying what is missing.
pub fn binary_and_scratch(tag: &str) -> Result<(PathBuf, PathBuf), std::process::ExitCode> {
    let exe = binary().map_err(|e| {
        eprintln!("error: {e}");
        std::process::ExitCode::FAILURE
    })?;
    let dir = std::env::temp_dir().join(format!("encircle-bench-{tag}-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    Ok((exe, dir))
}

/// The JSON a child printed on stdout (its `--json` summary or report), or, when there is none,
/// the child's own error: its exit status and the tail of its stderr, so that a run the
/// validator refused says why rather than "EOF while parsing".
pub fn child_json<T: serde::de::DeserializeOwned>(
    what: &str,
    status: std::process::ExitStatus,
    stdout: &[u8],
    stderr: &[u8],
) -> Result<T, String> {
    serde_json::from_slice(stdout)
        .map_err(|e| child_error(&format!("{what} printed no JSON ({e})"), status, stderr))
}

/// What a failed child said: `what`, its exit status and the tail of its stderr.
pub fn child_error(what: &str, status: std::process::ExitStatus, stderr: &[u8]) -> String {
    let tail = stderr_tail(stderr, 12);
    if tail.is_empty() {
        format!("{what}; it exited with {status}, nothing on stderr")
    } else {
        format!("{what}; it exited with {status}, its stderr ends:\n{tail}")
    }
}

/// The last `lines` lines of a child's stderr, trimmed.
pub fn stderr_tail(stderr: &[u8], lines: usize) -> String {
    let text = String::from_utf8_lossy(stderr);
    let all: Vec<&str> = text.trim_end().lines().collect();
    all[all.len().saturating_sub(lines)..].join("\n")
}

/// The median of `v` (NaN if empty); sorts `v`.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_child_without_json_is_reported_with_its_status_and_stderr() {
        use std::os::unix::process::ExitStatusExt;
        let status = std::process::ExitStatus::from_raw(2 << 8);
        let err = child_json::<serde_json::Value>(
            "N = 7: encircle run",
            status,
            b"",
            b"INFO start\nerror: swarm.n = 7: the spacing is below d_min\n",
        )
        .unwrap_err();
        assert!(
            err.starts_with("N = 7: encircle run printed no JSON (EOF"),
            "{err}"
        );
        assert!(
            err.contains("it exited with exit status: 2, its stderr ends:\nINFO"),
            "{err}"
        );
        assert!(
            err.ends_with("error: swarm.n = 7: the spacing is below d_min"),
            "{err}"
        );
        let ok: serde_json::Value = child_json("x", status, b"{\"n\": 3}", b"").unwrap();
        assert_eq!(ok["n"], 3);
        assert_eq!(stderr_tail(b"a\nb\nc\n", 2), "b\nc");
    }

    #[test]
    fn median_of_odd_even_and_empty() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 3.0);
        assert!(median(&mut []).is_nan());
    }
}
