//! The table is complete: it tiles every payload, and it names every constant, flag and payload
//! that `msg` declares.

use super::*;

/// The size of one element of `ty`.
fn element_size(ty: CType) -> usize {
    match ty {
        CType::U8 => 1,
        CType::U16 => 2,
        CType::U32 | CType::I32 => 4,
        CType::U64 | CType::I64 | CType::F64 => 8,
        CType::Payload(name) => payloads()
            .into_iter()
            .find(|p| p.name == name)
            .map(|p| p.size)
            .unwrap_or(0),
    }
}

/// Fields that follow each other without a gap, from offset 0 to the struct's end: a field left
/// out of the table (or a padding hole, which a C or Python reader would get wrong) fails this.
#[test]
fn every_payload_is_tiled_by_its_fields() {
    for p in payloads() {
        let mut end = 0;
        for f in &p.fields {
            assert_eq!(
                f.offset, end,
                "{}.{}: a gap before it (a field missing from the table?)",
                p.name, f.name
            );
            assert_eq!(
                f.size,
                f.count * element_size(f.ty),
                "{}.{}: size",
                p.name,
                f.name
            );
            end = f.offset + f.size;
        }
        assert_eq!(
            end, p.size,
            "{}: the fields end before the struct (a field missing?)",
            p.name
        );
        assert_eq!(p.size % p.align, 0, "{}", p.name);
    }
}

/// `pub const NAME` in the text of `src` (a Rust module), except `ALL` lists and `const fn`s.
fn consts_declared(src: &str) -> Vec<String> {
    src.lines()
        .filter_map(|l| l.trim().strip_prefix("pub const "))
        .filter(|l| !l.starts_with("fn "))
        .filter_map(|l| l.split(':').next())
        .map(|n| n.trim().to_string())
        .filter(|n| n != "ALL")
        .collect()
}

#[test]
fn every_constant_and_payload_of_msg_is_in_the_table() {
    let src = include_str!("../msg.rs");
    let mut named: Vec<String> = constants().iter().map(|c| c.name.to_string()).collect();
    for g in flag_groups() {
        named.extend(g.values.iter().map(|(n, _)| n.to_string()));
    }
    for c in consts_declared(src) {
        assert!(
            named.contains(&c),
            "msg.rs declares `{c}`, which the contract does not list"
        );
    }
    let mut modules = src
        .lines()
        .filter_map(|l| l.strip_prefix("pub mod "))
        .map(|l| l.trim_end_matches(" {"));
    assert!(modules.all(|m| flag_groups()
        .iter()
        .any(|g| g.module == format!("msg::{m}"))));
    let type_names = src.matches("#[type_name(").count();
    assert_eq!(
        type_names,
        payloads().len(),
        "a payload of msg.rs is missing from the table"
    );
}

#[test]
fn type_names_are_the_types_own_and_versioned() {
    let all = payloads();
    for p in &all {
        assert!(
            p.type_name
                .starts_with(&format!("encircle::msg::{}::v", p.name)),
            "{}",
            p.type_name
        );
    }
    let setpoint = all.iter().find(|p| p.name == "Setpoint").unwrap();
    assert_eq!(setpoint.type_name, "encircle::msg::Setpoint::v2");
    let target = &all
        .iter()
        .find(|p| p.name == "StateHeader")
        .unwrap()
        .fields
        .last()
        .cloned()
        .unwrap();
    assert_eq!(
        (target.name, target.ty, target.count),
        ("target", CType::Payload("TargetState"), 1)
    );
}

#[test]
fn enum_values_are_the_wire_values() {
    let all = enums();
    let get = |e: &str, v: &str| {
        let e = all.iter().find(|d| d.name == e).unwrap();
        e.values.iter().find(|(n, _)| n == v).map(|(_, x)| *x)
    };
    assert_eq!(get("SetpointKind", "Skip"), Some(2));
    assert_eq!(get("SolveStatus", "InvalidInput"), Some(6));
    assert_eq!(get("FaultKind", "LinkCut"), Some(13));
    assert_eq!(get("LifecycleKind", "SideReady"), Some(5));
    assert_eq!(get("LifecycleKind", "PeerRefused"), Some(6));
    assert_eq!(
        all.iter().map(|e| e.values.len()).collect::<Vec<_>>(),
        [3, 7, 14, 6]
    );
}

#[test]
fn service_parameters_follow_the_swarm_size_the_mode_and_the_link() {
    let plain = RunShape::new(3, false, false);
    let state = plain.state().params;
    assert_eq!(
        (state.max_publishers, state.max_subscribers, state.max_nodes),
        (1, 9, 11)
    );
    assert!(
        state.safe_overflow,
        "realtime: a slow reader loses the oldest"
    );
    assert!(!RunShape::new(3, true, false).state().params.safe_overflow);
    let linked = RunShape::new(3, false, true);
    assert_eq!(linked.state().params.max_subscribers, 9 + TUNNEL_PORTS);
    assert_eq!(
        linked.setpoint_event().params.max_nodes,
        (3 + SPARE + 2) + (2 + SPARE + 2)
    );
    assert_eq!(RunShape::new(5000, false, false).n, MAX_UAVS);
    // Agent hosts of 4: ⌈10 / 4⌉ setpoint services, the last of two UAVs, one notifier each.
    let hosts = RunShape::new(10, false, false).with_batch(4);
    assert_eq!(hosts.setpoint_groups(), 3);
    assert_eq!(hosts.setpoint_uavs(2), 8..10);
    assert_eq!(hosts.setpoint_group_of(9), 2);
    assert_eq!(hosts.setpoint(2).slice_len, Some(4));
    assert_eq!(hosts.setpoint_event().params.max_notifiers, 3 + SPARE);
    assert_eq!(RunShape::new(3, false, false).with_batch(9).batch, 3);
    let names: Vec<String> = plain.services("r1").into_iter().map(|s| s.name).collect();
    assert_eq!(
        names,
        [
            "state",
            "state",
            "setpoint/<g>",
            "setpoint",
            "control",
            "fault",
            "lifecycle"
        ]
        .map(|s| format!("encircle/r1/{s}"))
    );
}

#[test]
fn the_json_has_the_documented_keys() {
    let json =
        serde_json::to_value(Contract::new(Some("r1"), RunShape::new(3, true, false))).unwrap();
    assert_eq!(json["domain"]["prefix"], file_prefix("r1"));
    assert_eq!(json["constants"]["NO_SETPOINT"], u64::MAX);
    assert_eq!(json["flags"]["control"]["SHUTDOWN"], 3);
    assert_eq!(json["enums"]["SetpointKind"]["Mpc"], 1);
    assert_eq!(json["payloads"][2]["fields"][0]["type"], "u64");
    let state = &json["services"][0];
    assert_eq!(state["pattern"], "publish_subscribe");
    // A slice of the run's n entries under the state header.
    assert_eq!(state["payload"], "UavState");
    assert_eq!(state["slice_len"], 3);
    assert_eq!(state["user_header_payload"], "StateHeader");
    assert_eq!(
        state["user_header"]["type_name"],
        "encircle::msg::StateHeader::v1"
    );
    // One setpoint per UAV of its service (one agent per UAV here).
    assert_eq!(json["services"][2]["slice_len"], 1);
    assert_eq!(json["shape"]["batch"], 1);
    assert_eq!(json["services"][2]["user_header"]["size"], 0);
    assert_eq!(state["safe_overflow"], false);
    assert_eq!(state["subscriber_max_buffer_size"], RECORDER_BUFFER);
    let event = &json["services"][1];
    assert_eq!(event["pattern"], "event");
    assert_eq!(event["event_id_max_value"], MAX_UAVS);
    assert_eq!(json["services"][2]["count"], 3);
    let none = serde_json::to_value(Contract::new(None, RunShape::new(1, false, false))).unwrap();
    assert!(none["run_id"].is_null() && none["domain"].is_null());
    assert_eq!(none["services"][0]["name"], "encircle/<run>/state");
}
