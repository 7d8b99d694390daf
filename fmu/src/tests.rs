//! The importer's checks on small archives written here: the refusals of [`Fmu::open`] and of
//! [`Binding::new`], each naming what is missing. (Flying real FMUs is tests/tests/fmu_plant.rs's,
//! with the FMUs of `fmus/`.)

use std::io::Write;
use std::path::PathBuf;

use encircle_runtime::scenario::ScenarioSource;

use crate::{Binding, Causality, FmiVersion, Fmu, MapError, OpenError, ValueType};

/// A zip at a fresh temporary path with `files` (name, content).
fn archive(tag: &str, files: &[(&str, &str)]) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("encircle-fmu-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("{tag}.fmu"));
    let mut z = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    let opts = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored);
    for (name, content) in files {
        z.start_file(*name, opts).unwrap();
        z.write_all(content.as_bytes()).unwrap();
    }
    z.finish().unwrap();
    path
}

const VARS2: &str = r#"<ModelVariables>
    <ScalarVariable name="x0" valueReference="1" causality="parameter" variability="fixed"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="y0" valueReference="2" causality="parameter" variability="fixed"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="X_d" valueReference="3" causality="input"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="Y_d" valueReference="4" causality="input"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="x" valueReference="5" causality="output"><Real/></ScalarVariable>
    <ScalarVariable name="y" valueReference="6" causality="output"><Real/></ScalarVariable>
    <ScalarVariable name="vx" valueReference="7" causality="output"><Real/></ScalarVariable>
    <ScalarVariable name="vy" valueReference="8" causality="output"><Real/></ScalarVariable>
    <ScalarVariable name="mode" valueReference="9" causality="parameter" variability="fixed"><Integer start="2"/></ScalarVariable>
  </ModelVariables>"#;

fn description2(interfaces: &str) -> String {
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="m" guid="{{0}}">
  {interfaces}
  {VARS2}
  <ModelStructure/>
</fmiModelDescription>"#
    )
}

const CS2: &str = r#"<CoSimulation modelIdentifier="m"/>"#;

fn scenario(sets: &[&str]) -> encircle_runtime::scenario::Scenario {
    let mut s = ScenarioSource::builtin();
    s.set("plant.fmu=/unused.fmu").unwrap();
    for a in sets {
        s.set(a).unwrap();
    }
    s.load().unwrap()
}

#[test]
fn a_missing_or_foreign_file_is_refused_naming_it() {
    let e = Fmu::open(std::path::Path::new("/no/such.fmu")).unwrap_err();
    assert!(matches!(e, OpenError::Unreadable { .. }), "{e}");
    assert!(e.to_string().contains("/no/such.fmu"), "{e}");
    let v1 = archive(
        "v1",
        &[(
            "modelDescription.xml",
            r#"<fmiModelDescription fmiVersion="1.0" modelName="m"></fmiModelDescription>"#,
        )],
    );
    let e = Fmu::open(&v1).unwrap_err();
    assert!(matches!(e, OpenError::Version { .. }), "{e}");
    assert!(e.to_string().contains("\"1.0\""), "{e}");
}

#[test]
fn a_model_exchange_only_fmu_is_refused_naming_its_interfaces() {
    let me = archive(
        "me",
        &[
            ("modelDescription.xml", &description2(r#"<ModelExchange modelIdentifier="m"/>"#)),
            ("binaries/linux64/m.so", ""),
        ],
    );
    let e = Fmu::open(&me).unwrap_err();
    assert!(matches!(e, OpenError::NotCoSimulation { .. }), "{e}");
    let s = e.to_string();
    assert!(s.contains("me.fmu") && s.contains("offers: ModelExchange"), "{s}");
}

#[test]
fn an_fmu_without_this_platforms_binary_is_refused_naming_the_folders() {
    let win = archive(
        "win",
        &[
            ("modelDescription.xml", &description2(CS2)),
            ("binaries/win64/m.dll", ""),
            ("binaries/darwin64/m.dylib", ""),
        ],
    );
    let s = Fmu::open(&win).unwrap_err().to_string();
    assert!(s.contains("looked for binaries/linux64/m.so"), "{s}");
    assert!(s.contains("binaries/ for darwin64, win64"), "{s}");
    let none = archive("none", &[("modelDescription.xml", &description2(CS2))]);
    let s = Fmu::open(&none).unwrap_err().to_string();
    assert!(s.contains("no binaries/ folder"), "{s}");
}

#[test]
fn the_description_and_the_map_are_read_once_into_value_references() {
    let ok = archive(
        "ok",
        &[
            ("modelDescription.xml", &description2(CS2)),
            ("binaries/linux64/m.so", ""),
        ],
    );
    let fmu = Fmu::open(&ok).unwrap();
    let d = fmu.description();
    assert_eq!(d.version, FmiVersion::V2);
    assert_eq!(d.co_simulation.as_deref(), Some("m"));
    assert_eq!(d.platforms, ["linux64"]);
    let mode = d.variable("mode").unwrap();
    assert_eq!(
        (mode.causality, mode.value_type, mode.start.as_deref()),
        (Causality::Parameter, ValueType::Int32, Some("2"))
    );
    let s = scenario(&[r#"plant.fmu_map.acceleration=[]"#, "plant.fmu_map.constants=[]"]);
    let b = Binding::new(&fmu, &s.plant).unwrap();
    assert_eq!(b.inputs, [3, 4]);
    assert_eq!(b.outputs, [5, 6, 7, 8]);
    assert_eq!(b.initial, [1, 2]);
    assert!(!b.takes_acceleration() && !b.has_heading());
    // The defaults want a_x, a_y and the six constants, which this FMU has not.
    let e = Binding::new(&fmu, &scenario(&[]).plant).unwrap_err();
    let s = e.to_string();
    assert!(matches!(e, MapError::Missing { .. }), "{s}");
    assert!(s.contains("plant.fmu_map.acceleration") && s.contains("\"a_x\""), "{s}");
    assert!(s.contains("its input variables: X_d, Y_d"), "{s}");
    let bad = |sets: &[&str]| {
        let mut all = vec!["plant.fmu_map.acceleration=[]", "plant.fmu_map.constants=[]"];
        all.extend_from_slice(sets);
        Binding::new(&fmu, &scenario(&all).plant).unwrap_err()
    };
    let e = bad(&[r#"plant.fmu_map.position=["x", "X_d"]"#]);
    assert!(e.to_string().contains("\"X_d\" is input, not output"), "{e}");
    let e = bad(&["plant.fmu_parameters.mode=1"]);
    assert!(matches!(e, MapError::Type { .. }), "{e}");
    let e = bad(&["plant.fmu_parameters.nosuch=1"]);
    let s = e.to_string();
    assert!(s.contains("plant.fmu_parameters.nosuch") && s.contains("x0, y0, mode"), "{s}");
}
