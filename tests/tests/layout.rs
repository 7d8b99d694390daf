//! The payload types have the size, alignment and type names the contract says (docs/ARCHITECTURE.md §2).

use std::mem::{align_of, size_of};

use encircle_runtime::msg::{
    FaultCommand, LifecycleEvent, Setpoint, StateHeader, TargetState, UavState, MAX_UAVS,
};
use encircle_runtime::ZeroCopySend;

#[test]
fn max_uavs_is_at_least_1024() {
    const { assert!(MAX_UAVS >= 1024) };
}

#[test]
fn sizes_and_alignment_are_fixed() {
    assert_eq!(size_of::<TargetState>(), 48);
    assert_eq!(size_of::<UavState>(), 96);
    assert_eq!(size_of::<StateHeader>(), 40 + 8 + 48);
    assert_eq!(size_of::<Setpoint>(), 176);
    assert_eq!(size_of::<FaultCommand>(), 80);
    assert_eq!(size_of::<LifecycleEvent>(), 48);
    for a in [
        align_of::<TargetState>(),
        align_of::<UavState>(),
        align_of::<StateHeader>(),
        align_of::<Setpoint>(),
        align_of::<FaultCommand>(),
        align_of::<LifecycleEvent>(),
    ] {
        assert_eq!(a, 8);
    }
}

#[test]
fn field_offsets_match_the_contract() {
    assert_eq!(std::mem::offset_of!(StateHeader, tick), 0);
    assert_eq!(std::mem::offset_of!(StateHeader, publish_ns), 24);
    assert_eq!(std::mem::offset_of!(StateHeader, n), 40);
    assert_eq!(std::mem::offset_of!(StateHeader, target), 48);
    assert_eq!(std::mem::offset_of!(UavState, stamp_tick), 80);
    assert_eq!(std::mem::offset_of!(UavState, flags), 88);
    assert_eq!(std::mem::offset_of!(Setpoint, reply_tick), 8);
    assert_eq!(std::mem::offset_of!(Setpoint, tick), 24);
    assert_eq!(std::mem::offset_of!(Setpoint, cmd), 88);
    assert_eq!(std::mem::offset_of!(Setpoint, input), 128);
    assert_eq!(std::mem::offset_of!(FaultCommand, params), 32);
    assert_eq!(std::mem::offset_of!(LifecycleEvent, pid), 8);
    assert_eq!(std::mem::offset_of!(LifecycleEvent, far_agents), 20);
    assert_eq!(std::mem::offset_of!(LifecycleEvent, at_ns), 24);
    assert_eq!(std::mem::offset_of!(LifecycleEvent, sent_ns), 40);
}

#[test]
fn type_names_are_versioned_and_module_independent() {
    // SAFETY: type_name is unsafe only because implementors must return a stable name.
    let names = unsafe {
        [
            <TargetState as ZeroCopySend>::type_name(),
            <UavState as ZeroCopySend>::type_name(),
            <StateHeader as ZeroCopySend>::type_name(),
            <Setpoint as ZeroCopySend>::type_name(),
            <FaultCommand as ZeroCopySend>::type_name(),
            <LifecycleEvent as ZeroCopySend>::type_name(),
        ]
    };
    assert_eq!(
        names,
        [
            "encircle::msg::TargetState::v1",
            "encircle::msg::UavState::v2",
            "encircle::msg::StateHeader::v1",
            "encircle::msg::Setpoint::v2",
            "encircle::msg::FaultCommand::v2",
            "encircle::msg::LifecycleEvent::v1",
        ]
    );
}
