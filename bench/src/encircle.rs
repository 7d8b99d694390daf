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

/// The median of `v` (NaN if empty); sorts `v`.
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_even_and_empty() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 3.0);
        assert!(median(&mut []).is_nan());
    }
}
