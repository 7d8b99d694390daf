//! The C header of the library, `include/encircle_lib.h`, generated from this crate: the
//! declarations are written beside nothing else, and every struct's size and field offsets are
//! asserted in the header from what this build measured, so a C user compiled against a stale
//! header fails to compile. The test below fails when the file drifts (`ENCIRCLE_BLESS=1`
//! rewrites it).

use std::fmt::Write;
use std::mem::{align_of, offset_of, size_of};

use encircle_plant::Measured;

use crate::agent::{EncircleAgentInfo, EncircleView};
use crate::plant::{EncirclePlantInfo, EncirclePlantReport, EncircleVehicleModel};

/// The declarations, in C; the layouts they describe are asserted after them.
const DECLARATIONS: &str = include_str!("header_decls.h");

/// A struct's name, size, alignment and fields with their offsets.
struct Layout {
    name: &'static str,
    size: usize,
    align: usize,
    fields: Vec<(&'static str, usize)>,
}

macro_rules! layout {
    ($c:literal, $t:ty, [$($f:ident),* $(,)?]) => {
        Layout {
            name: $c,
            size: size_of::<$t>(),
            align: align_of::<$t>(),
            fields: vec![$((stringify!($f), offset_of!($t, $f))),*],
        }
    };
}

fn layouts() -> Vec<Layout> {
    vec![
        layout!(
            "EncircleMeasured",
            Measured,
            [x, y, vx, vy, theta, speed, applied]
        ),
        layout!(
            "EncirclePlantInfo",
            EncirclePlantInfo,
            [
                n,
                vehicle,
                lockstep,
                tick_s,
                total_ticks,
                qball_kx,
                qball_by,
                unicycle_v_min,
                unicycle_initial_heading
            ]
        ),
        layout!(
            "EncircleVehicleModel",
            EncircleVehicleModel,
            [
                user,
                initial_command,
                step,
                failsafe_command,
                land,
                take_off,
                measure
            ]
        ),
        layout!(
            "EncirclePlantReport",
            EncirclePlantReport,
            [completed, ticks, overruns, response_count, response_max_ns]
        ),
        layout!(
            "EncircleAgentInfo",
            EncircleAgentInfo,
            [n, uav, lockstep, tick_s, mpc_every, vehicle]
        ),
        layout!(
            "EncircleView",
            EncircleView,
            [header, uavs, n, release, mpc_tick]
        ),
    ]
}

/// The header of this build.
pub fn header() -> String {
    let mut h = String::from(DECLARATIONS);
    h.push_str("/* Layouts, as this build of the library measured them. */\n");
    for l in layouts() {
        let ty = l.name;
        let _ = writeln!(
            h,
            "ENCIRCLE_STATIC_ASSERT(sizeof({ty}) == {}, \"{ty}: size\");",
            l.size
        );
        let _ = writeln!(
            h,
            "ENCIRCLE_STATIC_ASSERT(ENCIRCLE_ALIGNOF({ty}) == {}, \"{ty}: alignment\");",
            l.align
        );
        for (f, off) in l.fields {
            let _ = writeln!(
                h,
                "ENCIRCLE_STATIC_ASSERT(offsetof({ty}, {f}) == {off}, \"{ty}.{f}: offset\");"
            );
        }
    }
    h.push_str(
        "\n#ifdef __cplusplus\n} /* extern \"C\" */\n#endif\n\n#endif /* ENCIRCLE_LIB_H */\n",
    );
    h
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_checked_in_header_is_this_builds() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../include/encircle_lib.h");
        let want = super::header();
        if std::env::var_os("ENCIRCLE_BLESS").is_some() {
            std::fs::write(path, &want).unwrap();
        }
        let have = std::fs::read_to_string(path).unwrap_or_default();
        assert!(
            have == want,
            "include/encircle_lib.h drifted from the library: regenerate it with \
             ENCIRCLE_BLESS=1 cargo test --release -p encircle-ffi"
        );
    }
}
