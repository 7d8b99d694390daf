//! Why a service would not open, in the terms of a run: iceoryx2 says `IncompatibleTypes` or
//! `IncompatibleOverflowBehavior`; a bench author needs to know which build, which mode or which
//! swarm size disagrees. These compare the existing service's static configuration with what
//! the contract asks for, the way iceoryx2's own open check does (a count may be larger than
//! asked, the payload and the overflow mode must be equal).

use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};
use iceoryx2::service::static_config::StaticConfig;

use crate::contract::{EventParams, PubSubParams, TypeInfo};

/// `on (a realtime run)` / `off (a lockstep run)`.
fn overflow_mode(safe_overflow: bool) -> &'static str {
    if safe_overflow {
        "on (a realtime run)"
    } else {
        "off (a lockstep run)"
    }
}

/// `"<what> <existing> < <wanted> needed"` when the existing service has fewer than needed.
fn fewer(what: &str, existing: usize, wanted: usize) -> Option<String> {
    (existing < wanted).then(|| format!("{what} {existing} < {wanted} needed"))
}

/// What differs between the type a service carries and the one this build sends (`what`:
/// `payload` or `user header`).
fn type_difference(what: &str, existing: &TypeDetail, wanted: TypeInfo) -> Option<String> {
    let name = existing.type_name().to_string();
    let (size, align) = (existing.size(), existing.alignment());
    if name != wanted.type_name {
        Some(format!(
            "{what} type name {name}, expected {} (size {size}, expected {}): the service was \
             created by another build; build every process of the run from one tree",
            wanted.type_name, wanted.size
        ))
    } else if (existing.variant() == TypeVariant::Dynamic) != wanted.slice {
        let (is, expected) = match wanted.slice {
            true => ("one value", "a slice of them"),
            false => ("a slice", "one value"),
        };
        Some(format!(
            "{what} {name} is {is}, expected {expected}: the service was created by another \
             build (setpoint services carry a slice since agent hosts batch their setpoints); \
             build every process of the run from one tree"
        ))
    } else if (size, align) != (wanted.size, wanted.align) {
        Some(format!(
            "{what} {name} has size {size} and alignment {align}, expected {} and {}: a build \
             changed the layout without a new version in the type name",
            wanted.size, wanted.align
        ))
    } else {
        None
    }
}

/// The differences between an existing publish-subscribe service and the contract's `wanted`,
/// for a payload of type `payload` with user header `header`. Empty when iceoryx2 would accept
/// them.
pub(crate) fn pubsub_differences(
    existing: &StaticConfig,
    wanted: &PubSubParams,
    payload: TypeInfo,
    header: TypeInfo,
) -> Vec<String> {
    let e = existing.publish_subscribe();
    let types = e.message_type_details();
    let mut out: Vec<String> = [
        type_difference("payload", &types.payload, payload),
        type_difference("user header", &types.user_header, header),
    ]
    .into_iter()
    .flatten()
    .collect();
    if e.has_safe_overflow() != wanted.safe_overflow {
        out.push(format!(
            "created with safe overflow {} but opened with it {}: is the scenario's \
             timing.mode the same for every process of the run?",
            overflow_mode(e.has_safe_overflow()),
            overflow_mode(wanted.safe_overflow)
        ));
    }
    let counts = [
        fewer("max_publishers", e.max_publishers(), wanted.max_publishers),
        fewer(
            "max_subscribers",
            e.max_subscribers(),
            wanted.max_subscribers,
        ),
        fewer("max_nodes", e.max_nodes(), wanted.max_nodes),
        fewer(
            "subscriber_max_buffer_size",
            e.subscriber_max_buffer_size(),
            wanted.subscriber_max_buffer_size,
        ),
        fewer(
            "subscriber_max_borrowed_samples",
            e.subscriber_max_borrowed_samples(),
            wanted.subscriber_max_borrowed_samples,
        ),
        fewer("history_size", e.history_size(), wanted.history_size),
    ];
    out.extend(with_size_hint(counts));
    out
}

/// The differences between an existing event service and the contract's `wanted`.
pub(crate) fn event_differences(existing: &StaticConfig, wanted: &EventParams) -> Vec<String> {
    let e = existing.event();
    let mut out = with_size_hint([
        fewer("max_notifiers", e.max_notifiers(), wanted.max_notifiers),
        fewer("max_listeners", e.max_listeners(), wanted.max_listeners),
        fewer("max_nodes", e.max_nodes(), wanted.max_nodes),
    ]);
    // Every event service of every run takes ids up to MAX_UAVS whatever the swarm: fewer is
    // another build, or a bench that chose its own limit.
    let ids = fewer(
        "event_id_max_value",
        e.event_id_max_value(),
        wanted.event_id_max_value,
    );
    out.extend(ids.map(|d| {
        d + ": the service was created by another build or a bench with a limit of its own; \
             create it with the contract's event_id_max_value"
    }));
    out
}

/// The counts that are too small, the last with the usual cause: the service was created for
/// another swarm size or without a link.
fn with_size_hint<const N: usize>(counts: [Option<String>; N]) -> Vec<String> {
    let mut out: Vec<String> = counts.into_iter().flatten().collect();
    if let Some(last) = out.last_mut() {
        last.push_str(
            ": the service was created for a smaller swarm or without a link; are swarm.n and \
             deploy.far_agents the same for every process of the run?",
        );
    }
    out
}
