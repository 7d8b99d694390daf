//! The contract as the Markdown tables of docs/PROTOCOL.md ("Payloads and services"), generated
//! so that the document cannot drift from the build (a test compares them).

use std::fmt::Write;

use super::{
    constants, enums, flag_groups, payloads, RunShape, ServiceEntry, ServiceKind, Value,
    RUN_PLACEHOLDER,
};

fn write_payloads(md: &mut String) {
    let _ = writeln!(md, "### Payloads\n");
    for p in payloads() {
        let _ = writeln!(
            md,
            "#### `{}`: type name `{}`, {} bytes, alignment {}\n",
            p.name, p.type_name, p.size, p.align
        );
        let _ = writeln!(
            md,
            "| field | offset | size | type | count |\n|---|---:|---:|---|---:|"
        );
        for f in &p.fields {
            let _ = writeln!(
                md,
                "| `{}` | {} | {} | {} | {} |",
                f.name,
                f.offset,
                f.size,
                f.ty.name(),
                f.count
            );
        }
        md.push('\n');
    }
}

fn write_values(md: &mut String) {
    let _ = writeln!(md, "### Constants\n\n| name | value |\n|---|---:|");
    for c in constants() {
        let v = match c.value {
            Value::Int(v) => v.to_string(),
            Value::Float(v) => format!("{v:?}"),
        };
        let _ = writeln!(md, "| `{}` | {v} |", c.name);
    }
    let _ = writeln!(md, "\n### Flags and event ids\n");
    for g in flag_groups() {
        let _ = writeln!(md, "`{}` ({}, `{}`):\n", g.key, g.about, g.module);
        let _ = writeln!(md, "| name | value |\n|---|---:|");
        for (name, v) in &g.values {
            let _ = writeln!(md, "| `{name}` | {v} |");
        }
        md.push('\n');
    }
    let _ = writeln!(md, "### Enums\n");
    for e in enums() {
        let _ = writeln!(md, "`{}` (the `u32` of `{}`):\n", e.name, e.field);
        let _ = writeln!(md, "| name | value |\n|---|---:|");
        for (name, v) in &e.values {
            let _ = writeln!(md, "| `{name}` | {v} |");
        }
        md.push('\n');
    }
}

/// One row of the services table.
fn service_row(s: &ServiceEntry) -> String {
    match &s.kind {
        ServiceKind::PublishSubscribe { params: p, .. } => format!(
            "| `{}` | publish-subscribe | `{}` | {} | {} | {} | {} | {} | {} | {} | – |",
            s.name,
            s.kind.carries().unwrap_or_default(),
            p.max_publishers,
            p.max_subscribers,
            p.max_nodes,
            p.subscriber_max_buffer_size,
            p.subscriber_max_borrowed_samples,
            p.history_size,
            if p.safe_overflow { "on" } else { "off" },
        ),
        ServiceKind::Event {
            params: p,
            event_ids,
        } => format!(
            "| `{}` | event | – | {} | {} | {} | – | – | – | – | {} ({event_ids}) |",
            s.name, p.max_notifiers, p.max_listeners, p.max_nodes, p.event_id_max_value
        ),
    }
}

fn write_services(md: &mut String, shape: RunShape) {
    let _ = writeln!(
        md,
        "### Services (N = {}, {}, {})\n",
        shape.n,
        if shape.lockstep {
            "lockstep"
        } else {
            "realtime"
        },
        if shape.bridged {
            "over a link"
        } else {
            "on one host"
        }
    );
    let _ = writeln!(
        md,
        "| service | pattern | payload | max publishers / notifiers | max subscribers / \
         listeners | max nodes | subscriber max buffer | max borrowed | history | safe overflow \
         | max event id |\n|---|---|---|---:|---:|---:|---:|---:|---:|---|---|"
    );
    for s in shape.services(RUN_PLACEHOLDER) {
        let _ = writeln!(md, "{}", service_row(&s));
    }
}

/// The tables of payloads, values and the services of a run of `shape`.
pub fn markdown(shape: RunShape) -> String {
    let mut md = String::new();
    write_payloads(&mut md);
    write_values(&mut md);
    write_services(&mut md, shape);
    md
}
