//! Helpers shared by the controllers' closed-loop tests.

/// The time after which `ok` holds to the end (samples every `step` s from t = 0), or `None` if
/// it fails at the end (docs/ARCHITECTURE.md §4.5: the settle time).
pub fn settle_time(ok: impl Iterator<Item = bool>, step: f64) -> Option<f64> {
    let mut last_bad = None;
    let mut n = 0;
    for (k, good) in ok.enumerate() {
        if !good {
            last_bad = Some(k);
        }
        n = k + 1;
    }
    match last_bad {
        None => Some(0.0),
        Some(k) if k + 1 == n => None,
        Some(k) => Some((k + 1) as f64 * step),
    }
}

pub fn show(t: Option<f64>) -> String {
    t.map_or_else(|| "never".to_owned(), |t| format!("{t:.2} s"))
}
