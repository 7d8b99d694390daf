//! The transport's start-up handshake, in one process over real iceoryx2 services (a unique run
//! id, its files removed at the end).

use std::time::Duration;

use encircle_runtime::clock::{monotonic_ns, Clock, MonotonicClock};
use encircle_runtime::msg::{flags, StateHeader, UavState};
use encircle_runtime::scenario::{RealtimeOptions, Wake};
use encircle_runtime::service::{Domain, AGENT_BUFFER};
use encircle_runtime::wake::PollWake;
use encircle_tests::unique_run_id;

/// Removes the run's files even when an assertion fails.
struct Files(String);

impl Drop for Files {
    fn drop(&mut self) {
        Domain::remove_files(&self.0);
    }
}

#[test]
fn the_plants_announcement_wakes_every_subscriber_without_a_sample() {
    let id = unique_run_id("announce");
    let _files = Files(id.clone());
    let domain = Domain::new(&id, 2, false).expect("domain");
    let node = domain.node("test").expect("node");
    let rx = [
        domain.state_rx(&node, 4).expect("state subscriber"),
        domain.state_rx(&node, 4).expect("state subscriber"),
    ];
    let sp_tx = domain.setpoint_tx(&node, 1).expect("setpoint publisher");
    let sp_rx = domain
        .setpoint_rx(&node, 4, false)
        .expect("setpoint subscribers");
    let tx = domain.state_tx(&node).expect("state publisher");
    assert_eq!(tx.subscribers(), 2);

    sp_rx.connect().expect("the plant connects to the agents");
    sp_tx.connect().expect("an agent connects to the plant");
    tx.announce().expect("announce");
    for r in &rx {
        let mut events = 0;
        r.listener()
            .timed_wait(|_| events += 1, Duration::from_secs(2))
            .expect("wait");
        assert_eq!(events, 1, "one wake-up each");
        assert!(r.receive().expect("receive").is_none(), "and no sample");
    }

    // The connections made ahead carry the first messages as usual.
    tx.publish(StateHeader::default(), 2, |_| UavState::default())
        .expect("publish");
    for r in &rx {
        let s = r.latest().expect("receive").expect("the first sample");
        assert_eq!((s.user_header().tick, s.payload().len()), (0, 2));
    }
    let mut sp = encircle_runtime::msg::Setpoint {
        uav: 1,
        ..Default::default()
    };
    sp.tick = 7;
    sp_tx.publish(&[sp]).expect("publish a setpoint");
    let mut got = Vec::new();
    sp_rx.drain(1, |s| got.push(s.tick)).expect("drain");
    assert_eq!(got, [7]);
}

/// Why every reader connects before the first sample: iceoryx2 makes a connection when its reader
/// first receives, and until then a lockstep (lossless) writer does not wait for a full buffer; what
/// does not fit is dropped. This is what cost the N = 1000 record one host's setpoints of tick 64
/// while the recorder was reading states.
#[test]
fn a_lockstep_reader_that_has_not_connected_loses_what_overflows_its_buffer() {
    let id = unique_run_id("unconnected");
    let _files = Files(id.clone());
    let domain = Domain::new(&id, 1, true).expect("domain");
    let node = domain.node("test").expect("node");
    let rx = domain.setpoint_rx(&node, 4, false).expect("subscriber");
    let tx = domain.setpoint_tx(&node, 0).expect("publisher");
    for tick in 0..10 {
        let sp = encircle_runtime::msg::Setpoint {
            tick,
            ..Default::default()
        };
        tx.publish(&[sp]).expect("a publish that does not block");
    }
    let mut got = Vec::new();
    rx.drain(0, |s| got.push(s.tick)).expect("drain");
    assert_eq!(got, [0, 1, 2, 3], "the buffer's worth, the rest dropped");
}

/// An agent host's setpoints travel as one sample of its service, with one notification: the
/// reader gets them in the order sent, and the service's UAVs are the scenario's groups of
/// `agents_per_process` (the last one shorter).
#[test]
fn a_hosts_setpoints_are_one_sample_with_one_wake_up() {
    let id = unique_run_id("batch");
    let _files = Files(id.clone());
    let domain = Domain::new(&id, 5, false).expect("domain").batched(2);
    let shape = domain.shape();
    assert_eq!(shape.setpoint_groups(), 3);
    assert_eq!(
        (0..3).map(|g| shape.setpoint_uavs(g)).collect::<Vec<_>>(),
        [0..2, 2..4, 4..5]
    );
    let node = domain.node("test").expect("node");
    let rx = domain.setpoint_rx(&node, 4, true).expect("subscribers");
    let tx = domain.setpoint_tx(&node, 1).expect("publisher");
    assert_eq!(tx.uavs(), 2..4);
    rx.connect().expect("connect");
    tx.connect().expect("connect");
    let sp = |uav: u32, tick: u64| encircle_runtime::msg::Setpoint {
        uav,
        tick,
        ..Default::default()
    };
    tx.publish(&[sp(2, 7), sp(3, 7)])
        .expect("one sample for two UAVs");
    tx.publish(&[sp(3, 8)]).expect("a UAV that answered alone");
    tx.publish(&[]).expect("nothing to send, and nothing sent");
    let err = tx
        .publish(&[sp(2, 9), sp(3, 9), sp(2, 9)])
        .expect_err("more setpoints than the service's UAVs");
    assert!(
        err.to_string().contains("3 setpoints in one sample"),
        "{err}"
    );

    let mut ids = Vec::new();
    rx.listener()
        .expect("a listener")
        .timed_wait(|e| ids.push(e.id.as_value()), Duration::from_secs(2))
        .expect("wait");
    ids.dedup();
    assert_eq!(ids, [1], "the service's index wakes the reader");
    let mut got = Vec::new();
    rx.drain(1, |s| got.push((s.uav, s.tick))).expect("drain");
    assert_eq!(got, [(2, 7), (3, 7), (3, 8)]);
    let mut none = Vec::new();
    rx.drain(0, |s| none.push(s.uav)).expect("drain");
    assert!(none.is_empty());
}

/// A state sample is the header and exactly the run's N entries, written and read in place
/// over a real iceoryx2 service: nothing is sized for `MAX_UAVS`.
#[test]
fn a_state_sample_carries_exactly_the_swarms_entries() {
    let run = unique_run_id("slice");
    let _files = Files(run.clone());
    let n = 5;
    let domain = Domain::new(&run, n, false).expect("domain");
    let node = domain.node("layout-test").expect("node");
    let rx = domain.state_rx(&node, AGENT_BUFFER).expect("state rx");
    let tx = domain.state_tx(&node).expect("state tx");
    assert_eq!(tx.max_len(), n, "the service's samples hold N entries");
    let head = StateHeader {
        tick: 7,
        t_ns: 70_000_000,
        n: 99, // `publish` sets n from the entries it writes
        ..StateHeader::default()
    };
    let entry = |i: usize| UavState {
        x: i as f64,
        stamp_tick: 7,
        flags: flags::ACTIVE,
        ..UavState::default()
    };
    tx.publish(head, n, entry).expect("publish");
    let sample = rx.receive().expect("receive").expect("a sample");
    let (got, uavs) = (sample.user_header(), sample.payload());
    assert_eq!((got.tick, got.t_ns, got.n), (7, 70_000_000, n as u32));
    assert!(got.publish_ns > 0, "publish stamps publish_ns");
    assert_eq!(uavs.len(), n);
    assert!(uavs.iter().enumerate().all(|(i, u)| *u == entry(i)));
    drop(sample);
    // More entries than the run's N do not fit the service's samples: an error, not a panic.
    assert!(tx.publish(head, n + 1, entry).is_err());
}

/// `wake = "poll"` over a real service: a plant publishing on a 10 ms schedule (each sample
/// 200 µs after its ideal time), and a reader that learns the schedule and then finds the
/// samples by sleeping to them and polling, instead of blocking on the event.
#[test]
fn a_reader_that_learned_the_schedule_finds_the_samples_by_polling() {
    const T: u64 = 10_000_000;
    const TICKS: u64 = 80;
    let id = unique_run_id("pollwake");
    let _files = Files(id.clone());
    let domain = Domain::new(&id, 1, false).expect("domain");
    let node = domain.node("test").expect("node");
    let rx = domain.state_rx(&node, AGENT_BUFFER).expect("state rx");
    let opts = RealtimeOptions {
        wake: Wake::Poll,
        // A wide window: the test is about finding samples, not about a machine's latency.
        wake_lead_us: 2_000,
        wake_poll_us: 2_000,
        ..RealtimeOptions::default()
    };
    let mut wake = PollWake::new(&opts, T, true);
    let epoch = monotonic_ns() + 20_000_000;
    let plant = std::thread::spawn(move || {
        let domain = Domain::new(&id, 1, false).expect("domain");
        let node = domain.node("plant").expect("node");
        let tx = domain.state_tx(&node).expect("state tx");
        for k in 0..TICKS {
            let ideal_ns = epoch + k * T;
            MonotonicClock::default().sleep_until(ideal_ns + 200_000);
            let head = StateHeader {
                tick: k,
                ideal_ns,
                ..StateHeader::default()
            };
            tx.publish(head, 1, |_| UavState::default())
                .expect("publish");
        }
    });
    let (mut read, mut stamps) = (0, None);
    while read < TICKS {
        if !wake.before_wait(stamps.take(), &rx) {
            let _ = rx.listener().timed_wait(|_| {}, Duration::from_millis(100));
        }
        while let Some(s) = rx.receive().expect("receive") {
            let h = s.user_header();
            stamps = Some((h.ideal_ns, h.publish_ns));
            read = h.tick + 1;
        }
    }
    plant.join().unwrap();
    // The first 32 samples teach the schedule; most of the rest are found by polling.
    assert!(
        wake.found >= (TICKS - 32) / 2,
        "found {} missed {}",
        wake.found,
        wake.missed
    );
}
