//! The contract as a C header (`include/encircle.h`), generated from the table: the structs are
//! written from the measured layouts and checked against them by `_Static_assert`s, so a header
//! that compiles has the layout of this build.

use std::fmt::Write;

use super::{
    c_struct_name, constants, enums, flag_groups, payloads, service_name, CType, PayloadLayout,
    RunShape, TypeInfo, Value, VERSION,
};

/// `SetpointKind` → `SETPOINT_KIND`; `ACTIVE` stays `ACTIVE`.
fn screaming(name: &str) -> String {
    let mut out = String::new();
    let mut prev_lower = false;
    for c in name.chars() {
        if c.is_ascii_uppercase() && prev_lower {
            out.push('_');
        }
        prev_lower = c.is_ascii_lowercase() || c.is_ascii_digit();
        out.push(c.to_ascii_uppercase());
    }
    out
}

const PREAMBLE: &str = r#"/*
 * The shared-memory payloads of Encircle, for C and C++ benches (C11 or C++11).
 *
 * GENERATED from the Rust types (runtime/src/contract.rs): do not edit. Regenerate with
 *     encircle contract --c-header > include/encircle.h
 * (the test tests/tests/contract.rs fails when this file drifts; ENCIRCLE_BLESS=1 rewrites it).
 *
 * Every payload is plain data (fixed-width integers and doubles, no padding), laid out as the
 * Rust #[repr(C)] type; the static assertions check size, alignment and every offset against
 * what the Rust build measured. A service carries the payload's type name (*_TYPE_NAME), size
 * and alignment, and the user header "()" (size 0, alignment 1): open it with exactly these.
 * The state service is the exception: its payload is a slice of N EncircleUavState (N the
 * run's swarm size; iceoryx2 records the element's type name, size and alignment) under the
 * user header EncircleStateHeader (ENCIRCLE_STATE_*).
 * The service names and creation parameters of a run: `encircle contract --json`, and
 * docs/PROTOCOL.md, "Payloads and services".
 */
#ifndef ENCIRCLE_H
#define ENCIRCLE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
#define ENCIRCLE_STATIC_ASSERT(cond, msg) static_assert(cond, msg)
#define ENCIRCLE_ALIGNOF(type) alignof(type)
#else
#define ENCIRCLE_STATIC_ASSERT(cond, msg) _Static_assert(cond, msg)
#define ENCIRCLE_ALIGNOF(type) _Alignof(type)
#endif
"#;

/// A C literal of `value`, typed as `ty` (`UINT64_C(…)`, `1.0e4`).
fn literal(value: Value, ty: CType) -> String {
    match (value, ty) {
        (Value::Int(v), CType::U64) => format!("UINT64_C({v})"),
        (Value::Int(v), _) => format!("UINT32_C({v})"),
        (Value::Float(v), _) => format!("{v:?}"),
    }
}

fn write_values(h: &mut String) {
    let _ = writeln!(
        h,
        "\n#define ENCIRCLE_VERSION \"{VERSION}\"\n\n/* Constants (msg). */"
    );
    for c in constants() {
        let _ = writeln!(h, "#define ENCIRCLE_{} {}", c.name, literal(c.value, c.ty));
    }
    for g in flag_groups() {
        let _ = writeln!(h, "\n/* {}: {} ({}). */", g.key, g.about, g.module);
        for (name, v) in &g.values {
            let _ = writeln!(
                h,
                "#define ENCIRCLE_{}_{name} UINT32_C({v})",
                screaming(g.key)
            );
        }
    }
    for e in enums() {
        let (ty, prefix) = (c_struct_name(e.name), screaming(e.name));
        let _ = writeln!(
            h,
            "\n/* {}: the values of {} (a uint32_t). */",
            e.name, e.field
        );
        let _ = writeln!(h, "typedef enum {ty} {{");
        for (name, v) in &e.values {
            let _ = writeln!(h, "    ENCIRCLE_{prefix}_{} = {v},", screaming(name));
        }
        let _ = writeln!(h, "}} {ty};");
    }
}

/// The service names as `printf` patterns of the run id (and the setpoint service's index).
fn write_service_names(h: &mut String) {
    let _ = writeln!(
        h,
        "\n/* Service names: printf patterns of the run id (%s) and the setpoint service's index g (%u).\n   \
         Setpoint service g carries a slice of up to `batch` EncircleSetpoint (swarm.agents_per_process;\n   \
         1, and g the UAV index, with one agent per UAV): those of UAVs g*batch .. (g+1)*batch. */"
    );
    let mut seen = Vec::new();
    for s in RunShape::new(1, false, false).services("%s") {
        let suffix = s
            .name
            .strip_prefix(&service_name("%s", ""))
            .unwrap_or(s.name.as_str());
        let macro_name = screaming(&suffix.replace("/<g>", "_group").replace('/', "_"));
        if !seen.contains(&macro_name) {
            let pattern = s.name.replace("<g>", "%u");
            let _ = writeln!(h, "#define ENCIRCLE_SERVICE_{macro_name} \"{pattern}\"");
            seen.push(macro_name);
        }
    }
    let u = TypeInfo::no_header();
    let _ = writeln!(
        h,
        "\n/* The user header of every publish-subscribe service but the state's. */"
    );
    let _ = writeln!(
        h,
        "#define ENCIRCLE_USER_HEADER_TYPE_NAME \"{}\"",
        u.type_name
    );
    let _ = writeln!(h, "#define ENCIRCLE_USER_HEADER_SIZE {}", u.size);
    let _ = writeln!(h, "#define ENCIRCLE_USER_HEADER_ALIGN {}", u.align);
    let _ = writeln!(
        h,
        "\n/* The state service: a slice of N EncircleUavState under an EncircleStateHeader. */\n\
         #define ENCIRCLE_STATE_PAYLOAD_TYPE_NAME ENCIRCLE_UAV_STATE_TYPE_NAME\n\
         #define ENCIRCLE_STATE_USER_HEADER_TYPE_NAME ENCIRCLE_STATE_HEADER_TYPE_NAME"
    );
}

/// Where a run's files are: the runtime root, the domain id and the file prefix
/// (crate::paths), with the id as an inline function.
fn write_domain(h: &mut String) {
    let _ = writeln!(
        h,
        r#"
/* The domain of a run (docs/PROTOCOL.md §2). A user's runs live in a runtime root only that user
   can enter: ENCIRCLE_XDG_SUBDIR under $XDG_RUNTIME_DIR when that is an absolute path, else
   ENCIRCLE_TMP_ROOT_FORMAT with the process's effective uid; at most ENCIRCLE_MAX_ROOT_LEN bytes
   with its trailing '/'. Domain `key` (the run id, or "<run id>.far" for the far side of a link)
   of user `uid` has the id encircle_domain_id(uid, key): its directory is <root>/<id>/ (the
   iceoryx2 root path, with the '/') and its iceoryx2 prefix is ENCIRCLE_PREFIX_FORMAT. */
#define ENCIRCLE_XDG_SUBDIR "{xdg}"
#define ENCIRCLE_TMP_ROOT_FORMAT "/tmp/encircle-%u"
#define ENCIRCLE_PREFIX_FORMAT "iox2_e%s_"
#define ENCIRCLE_MAX_ROOT_LEN {max_root}
#define ENCIRCLE_DOMAIN_ID_LEN 12

/* The id of domain `key` of user `uid`: the low 48 bits of 64-bit FNV-1a over the bytes of
   "<uid>:<key>" (uid in decimal), as 12 lower-case hex digits and a NUL in `out`. */
static inline void encircle_domain_id(uint32_t uid, const char *key, char out[13]) {{
    static const char hex[] = "0123456789abcdef";
    char digits[11];
    int n = 0, i;
    uint64_t h = UINT64_C(0xcbf29ce484222325);
    do {{
        digits[n++] = (char)('0' + uid % 10u);
        uid /= 10u;
    }} while (uid != 0u);
    while (n > 0) {{
        h = (h ^ (uint8_t)digits[--n]) * UINT64_C(0x100000001b3);
    }}
    h = (h ^ (uint8_t)':') * UINT64_C(0x100000001b3);
    for (; *key != '\0'; ++key) {{
        h = (h ^ (uint8_t)*key) * UINT64_C(0x100000001b3);
    }}
    for (i = 11; i >= 0; --i) {{
        out[i] = hex[h & 0xfu];
        h >>= 4;
    }}
    out[12] = '\0';
}}"#,
        xdg = crate::paths::XDG_SUBDIR,
        max_root = crate::paths::MAX_ROOT_LEN,
    );
}

fn write_payload(h: &mut String, p: &PayloadLayout) {
    let (ty, prefix) = (c_struct_name(p.name), screaming(p.name));
    let _ = writeln!(
        h,
        "\n/* {}: {} bytes, aligned to {}. */",
        p.name, p.size, p.align
    );
    let _ = writeln!(h, "#define ENCIRCLE_{prefix}_TYPE_NAME \"{}\"", p.type_name);
    let _ = writeln!(h, "#define ENCIRCLE_{prefix}_SIZE {}", p.size);
    let _ = writeln!(h, "#define ENCIRCLE_{prefix}_ALIGN {}", p.align);
    let _ = writeln!(h, "typedef struct {ty} {{");
    for f in &p.fields {
        let array = if f.count == 1 {
            String::new()
        } else {
            format!("[{}]", f.count)
        };
        let _ = writeln!(h, "    {} {}{array};", f.ty.c_name(), f.name);
    }
    let _ = writeln!(h, "}} {ty};");
    let check = |h: &mut String, cond: String, what: String| {
        let _ = writeln!(h, "ENCIRCLE_STATIC_ASSERT({cond}, \"{what}\");");
    };
    check(
        h,
        format!("sizeof({ty}) == {}", p.size),
        format!("{ty}: size"),
    );
    check(
        h,
        format!("ENCIRCLE_ALIGNOF({ty}) == {}", p.align),
        format!("{ty}: alignment"),
    );
    for f in &p.fields {
        let cond = format!("offsetof({ty}, {}) == {}", f.name, f.offset);
        check(h, cond, format!("{ty}.{}: offset", f.name));
    }
}

/// The header `include/encircle.h` of this build.
pub fn c_header() -> String {
    let mut h = String::from(PREAMBLE);
    write_values(&mut h);
    write_service_names(&mut h);
    write_domain(&mut h);
    for p in payloads() {
        write_payload(&mut h, &p);
    }
    h.push_str("\n#endif /* ENCIRCLE_H */\n");
    h
}

#[cfg(test)]
mod tests {
    #[test]
    fn names_become_screaming_snake_case() {
        assert_eq!(super::screaming("SetpointKind"), "SETPOINT_KIND");
        assert_eq!(super::screaming("AlmostSolved"), "ALMOST_SOLVED");
        assert_eq!(super::screaming("ACTIVE"), "ACTIVE");
        assert_eq!(super::screaming("fault_source"), "FAULT_SOURCE");
    }
}
