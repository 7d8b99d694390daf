//! An external plant (`[plant] external = true`, docs/PROTOCOL.md): the bench's own process
//! publishes the swarm's state, and the launcher, which did not start it, watches it through the
//! state service's publisher and iceoryx2's node list. What it sees is decided here, purely: the
//! supervisor feeds [`PlantWatch::step`] what the node list says and acts on the event.
//!
//! A plant that ends cleanly and one that crashes can look alike: once a crashed node's
//! resources are removed (any process that opens a service of the run does that), its publisher
//! is gone just as after a clean end. So a publisher that vanishes is judged by its effect: after
//! the `END` sample the agents and the recorder end by themselves; if none has within
//! [`END_GRACE`], the plant did not end the run, and the launcher does (`SHUTDOWN`).

use std::time::{Duration, Instant};

use encircle_runtime::service::Peer;

/// How long after the plant's publisher vanished some child must have ended for the end to be
/// the plant's own (its `END` reached them).
pub const END_GRACE: Duration = Duration::from_secs(2);

/// Where the external plant is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PlantWatch {
    /// No process publishes the state yet; the run gives up `timeout` after `since`.
    Awaited { since: Instant, timeout: Duration },
    /// This process publishes it.
    Live { pid: u32, name: String },
    /// Its publisher is gone since `since`, when `ended` children had ended: an end or a
    /// crash, which the children tell.
    Vanished {
        pid: u32,
        since: Instant,
        ended: usize,
    },
    /// It is gone: `crashed` if its process died holding the publisher (its agents and recorder
    /// then never get the END flag), otherwise it ended by itself.
    Gone { crashed: bool },
    /// It never came.
    NeverCame,
}

/// What changed, for the supervisor to say and do.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PlantEvent {
    Connected {
        pid: u32,
        name: String,
    },
    /// Ended by itself, having dropped its publisher (after its END flag, or a `SHUTDOWN`).
    Ended {
        pid: u32,
    },
    /// Its process died with the publisher still registered, or its publisher vanished and no
    /// child ended within [`END_GRACE`] (the `END` never came).
    Crashed {
        pid: u32,
    },
    /// It published and ended between two looks at the node list: never seen, but its END
    /// ended children cleanly.
    CameAndWent,
    /// Another process took over the state service (a restarted bench plant).
    Replaced {
        pid: u32,
        name: String,
    },
    NeverCame {
        waited: Duration,
    },
}

impl PlantWatch {
    pub fn new(now: Instant, timeout: Duration) -> Self {
        Self::Awaited {
            since: now,
            timeout,
        }
    }

    /// The next state from what the node list says of the state's publisher at `now`, and how
    /// many children of the run (agents, the recorder) have ended so far, and of them how many
    /// with success (which they do only on the plant's END).
    pub fn step(
        &self,
        publisher: Option<&Peer>,
        ended: usize,
        ended_clean: usize,
        now: Instant,
    ) -> (Self, Option<PlantEvent>) {
        match (self, publisher) {
            // A plant that came and ended between two looks at the node list (a short lockstep
            // run): its END reached children, which then ended cleanly.
            (Self::Awaited { .. }, None) if ended_clean > 0 => {
                (Self::Gone { crashed: false }, Some(PlantEvent::CameAndWent))
            }
            (Self::Awaited { .. }, Some(p)) if p.alive => {
                let event = PlantEvent::Connected {
                    pid: p.pid,
                    name: p.name.clone(),
                };
                (live(p), Some(event))
            }
            (Self::Awaited { since, timeout }, _) if now.duration_since(*since) > *timeout => {
                let waited = *timeout;
                (Self::NeverCame, Some(PlantEvent::NeverCame { waited }))
            }
            (Self::Live { pid, .. }, None) => {
                let vanished = Self::Vanished {
                    pid: *pid,
                    since: now,
                    ended,
                };
                (vanished, None)
            }
            // A child that ended since: the END reached it.
            (Self::Vanished { pid, ended: e0, .. }, None) if ended > *e0 => {
                let pid = *pid;
                (
                    Self::Gone { crashed: false },
                    Some(PlantEvent::Ended { pid }),
                )
            }
            (Self::Vanished { pid, since, .. }, None) if now.duration_since(*since) > END_GRACE => {
                let pid = *pid;
                (
                    Self::Gone { crashed: true },
                    Some(PlantEvent::Crashed { pid }),
                )
            }
            (Self::Vanished { .. }, Some(p)) if p.alive => {
                let event = PlantEvent::Replaced {
                    pid: p.pid,
                    name: p.name.clone(),
                };
                (live(p), Some(event))
            }
            (Self::Live { pid, .. }, Some(p)) if !p.alive => {
                let pid = *pid;
                (
                    Self::Gone { crashed: true },
                    Some(PlantEvent::Crashed { pid }),
                )
            }
            (Self::Live { pid, .. }, Some(p)) if p.pid != *pid => {
                let event = PlantEvent::Replaced {
                    pid: p.pid,
                    name: p.name.clone(),
                };
                (live(p), Some(event))
            }
            (state, _) => (state.clone(), None),
        }
    }

    /// Whether the run is over as far as the plant is concerned.
    pub fn is_over(&self) -> bool {
        matches!(self, Self::Gone { .. } | Self::NeverCame)
    }

    /// Whether the run failed because of the plant: it crashed or never came.
    pub fn failed(&self) -> bool {
        matches!(self, Self::Gone { crashed: true } | Self::NeverCame)
    }
}

fn live(p: &Peer) -> PlantWatch {
    PlantWatch::Live {
        pid: p.pid,
        name: p.name.clone(),
    }
}

impl PlantEvent {
    /// The launcher's line for it; `service` is the state service's name.
    pub fn line(&self, service: &str) -> String {
        match self {
            Self::Connected { pid, name } => {
                format!("encircle: external plant connected: node {name:?}, pid {pid}")
            }
            Self::Ended { pid } => format!("encircle: the external plant (pid {pid}) ended"),
            Self::CameAndWent => "encircle: external plant connected and ended between two looks \
                 at the node list (its END sample ended the run's processes)"
                .into(),
            Self::Crashed { pid } => format!(
                "error: the external plant (pid {pid}) died without ending the run; ending \
                 every process of it (SHUTDOWN)"
            ),
            Self::Replaced { pid, name } => format!(
                "encircle: another external plant took over {service}: node {name:?}, pid {pid}"
            ),
            Self::NeverCame { waited } => format!(
                "error: no external plant published on {service} within {} s \
                 (timing.startup_timeout): is the bench's plant started with this run id?",
                waited.as_secs_f64()
            ),
        }
    }
}

/// The launcher's line when no plant came although other processes joined the run's domain
/// (`foreign`: the live nodes the launcher did not start): a bench's plant whose open of the
/// state service failed (another type name, size, user header or overflow mode) is there but
/// never publishes, and the run id is right; it is named, with where to compare its parameters.
pub fn never_came_but(service: &str, run_id: &str, waited: Duration, foreign: &[Peer]) -> String {
    let who: Vec<String> = (foreign.iter())
        .map(|p| format!("node {:?} (pid {})", p.name, p.pid))
        .collect();
    format!(
        "error: no external plant published on {service} within {} s (timing.startup_timeout), \
         but {} joined the run's domain and never published the state: its open of the state \
         service may have failed (its own error says why): compare its type names, sizes and \
         service parameters with `encircle contract --run-id {run_id}`",
        waited.as_secs_f64(),
        who.join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn peer(pid: u32, alive: bool) -> Peer {
        Peer {
            pid,
            name: "bench-plant".into(),
            alive,
        }
    }

    fn secs(s: f64) -> Duration {
        Duration::from_secs_f64(s)
    }

    #[test]
    fn a_plant_that_connects_and_ends_by_itself_ends_the_run_cleanly() {
        let t0 = Instant::now();
        let w = PlantWatch::new(t0, secs(10.0));
        let (w, e) = w.step(None, 0, 0, t0 + secs(1.0));
        assert_eq!(e, None);
        let (w, e) = w.step(Some(&peer(7, true)), 0, 0, t0 + secs(2.0));
        assert!(matches!(e, Some(PlantEvent::Connected { pid: 7, .. })));
        let (w, e) = w.step(Some(&peer(7, true)), 0, 0, t0 + secs(60.0));
        assert_eq!(e, None, "a live plant past the start-up timeout is fine");
        // Its publisher goes first; the agents end on its END sample a moment later.
        let (w, e) = w.step(None, 0, 0, t0 + secs(61.0));
        assert_eq!(e, None);
        assert!(!w.is_over());
        let (w, e) = w.step(None, 1, 1, t0 + secs(61.1));
        assert_eq!(e, Some(PlantEvent::Ended { pid: 7 }));
        assert!(w.is_over() && !w.failed());
    }

    #[test]
    fn a_plant_that_came_and_went_between_two_looks_ended_the_run_cleanly() {
        let t0 = Instant::now();
        let w = PlantWatch::new(t0, secs(10.0));
        // A child that ended without success (a crash) is no evidence of a plant.
        let (w, e) = w.step(None, 1, 0, t0 + secs(0.1));
        assert_eq!(e, None);
        assert!(!w.is_over());
        let (w, e) = w.step(None, 3, 2, t0 + secs(0.2));
        assert_eq!(e, Some(PlantEvent::CameAndWent));
        assert!(w.is_over() && !w.failed());
        assert!(e.unwrap().line("s").contains("external plant connected"));
    }

    #[test]
    fn a_plant_that_dies_holding_the_publisher_fails_the_run() {
        let t0 = Instant::now();
        let (w, _) = PlantWatch::new(t0, secs(10.0)).step(Some(&peer(7, true)), 0, 0, t0);
        let (w, e) = w.step(Some(&peer(7, false)), 0, 0, t0 + secs(3.0));
        assert_eq!(e, Some(PlantEvent::Crashed { pid: 7 }));
        assert!(w.is_over() && w.failed());
    }

    #[test]
    fn a_publisher_that_vanishes_without_its_end_reaching_anyone_is_a_crash() {
        let t0 = Instant::now();
        // One agent had crashed before: it does not count as hearing the END.
        let (w, _) = PlantWatch::new(t0, secs(10.0)).step(Some(&peer(7, true)), 1, 1, t0);
        let (w, e) = w.step(None, 1, 1, t0 + secs(1.0));
        assert_eq!(e, None);
        let (w, e) = w.step(None, 1, 1, t0 + secs(1.0) + END_GRACE / 2);
        assert_eq!(e, None);
        let (w, e) = w.step(None, 1, 1, t0 + secs(1.1) + END_GRACE);
        assert_eq!(e, Some(PlantEvent::Crashed { pid: 7 }));
        assert!(w.failed());
    }

    #[test]
    fn no_plant_within_the_timeout_fails_the_run_and_says_so() {
        let t0 = Instant::now();
        let w = PlantWatch::new(t0, secs(10.0));
        let (w, e) = w.step(None, 0, 0, t0 + secs(9.9));
        assert_eq!(e, None);
        // A dead publisher left by an earlier bench does not count as a plant.
        let (w, e) = w.step(Some(&peer(3, false)), 0, 0, t0 + secs(9.95));
        assert_eq!(e, None);
        let (w, e) = w.step(None, 0, 0, t0 + secs(10.1));
        assert!(w.failed());
        let line = e.unwrap().line("encircle/r/state");
        assert!(
            line.contains("encircle/r/state") && line.contains("10 s"),
            "{line}"
        );
    }

    #[test]
    fn a_process_in_the_domain_that_never_published_is_named() {
        let line = never_came_but("encircle/r/state", "r", secs(10.0), &[peer(42, true)]);
        assert!(line.contains("node \"bench-plant\" (pid 42)"), "{line}");
        assert!(line.contains("`encircle contract --run-id r`"), "{line}");
        assert!(!line.contains("started with this run id"), "{line}");
    }

    #[test]
    fn a_new_plant_that_takes_over_is_followed() {
        let t0 = Instant::now();
        let (w, _) = PlantWatch::new(t0, secs(10.0)).step(Some(&peer(7, true)), 0, 0, t0);
        let (w, e) = w.step(Some(&peer(8, true)), 0, 0, t0 + secs(1.0));
        assert!(matches!(e, Some(PlantEvent::Replaced { pid: 8, .. })));
        assert_eq!(
            w,
            PlantWatch::Live {
                pid: 8,
                name: "bench-plant".into()
            }
        );
    }
}
