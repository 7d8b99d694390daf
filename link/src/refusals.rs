//! Peers that the TLS listener refused, told to the tunnel's loop.
//!
//! Zenoh has no callback for a link it refuses: its TLS listener (`zenoh-link-tls`) logs the
//! failed handshake, at warning level, and goes on accepting. This layer of the tunnel's
//! `tracing` subscriber takes those warnings (a peer that showed no certificate, one the run's
//! CA did not sign, one that spoke no TLS, a handshake that timed out) and queues their text;
//! the loop reports each as `peer_refused` on its side's `lifecycle` service, for the record.
//! The refusals come from Zenoh's threads, so the queue has a lock; the loop only takes it
//! outside its deadline-bound work (when it finds the count moved).

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::layer::{Context, Layer};

/// The refusals seen so far.
#[derive(Debug, Default)]
pub struct Refusals {
    count: AtomicU64,
    why: Mutex<Vec<String>>,
}

impl Refusals {
    /// How many refusals there were.
    pub fn count(&self) -> u64 {
        self.count.load(Ordering::Acquire)
    }

    /// The reasons of the refusals not taken yet.
    pub fn take(&self) -> Vec<String> {
        self.why
            .lock()
            .map(|mut w| std::mem::take(&mut *w))
            .unwrap_or_default()
    }

    fn push(&self, why: String) {
        if let Ok(mut w) = self.why.lock() {
            w.push(why);
        }
        self.count.fetch_add(1, Ordering::Release);
    }
}

/// Whether a warning of `zenoh-link-tls` is the refusal of a peer (not a problem of the
/// listener itself).
pub fn is_refusal(target: &str, message: &str) -> bool {
    target.starts_with("zenoh_link_tls")
        && (message.contains("Hint: increase the system open file limit")
            || message.contains("client cert")
            || message.contains("handshake"))
}

/// The `tracing` layer that feeds [`Refusals`].
pub struct RefusalLayer(pub Arc<Refusals>);

#[derive(Default)]
struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}

impl<S: Subscriber> Layer<S> for RefusalLayer {
    fn on_event(&self, event: &Event<'_>, _: Context<'_, S>) {
        let meta = event.metadata();
        if *meta.level() != Level::WARN || !meta.target().starts_with("zenoh_link_tls") {
            return;
        }
        let mut m = Message::default();
        event.record(&mut m);
        if is_refusal(meta.target(), &m.0) {
            let why =
                m.0.trim_end_matches(". Hint: increase the system open file limit.");
            self.0.push(why.to_string());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn handshake_failures_are_refusals_and_listener_failures_are_not() {
        let t = "zenoh_link_tls::unicast";
        assert!(is_refusal(
            t,
            "peer sent no certificates. Hint: increase the system open file limit."
        ));
        assert!(is_refusal(t, "Error getting client cert common name: x"));
        assert!(!is_refusal(
            t,
            "Can not accept TLS connections: bad address"
        ));
        assert!(!is_refusal(
            "zenoh_transport",
            "peer sent no certificates. Hint: increase"
        ));
    }
}
