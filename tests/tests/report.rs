//! `encircle report` works from the record alone: the same metrics as the run's summary, a CSV that
//! round-trips, real plots, truncated records and files that are not records.

use std::process::Command;
use std::time::Duration;

use encircle_tests::{encircle_bin, run_encircle, text, unique_run_id, Scratch};

fn report(args: &[&str]) -> std::process::Output {
    Command::new(encircle_bin())
        .arg("report")
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("encircle report")
}

/// Decodes a PNG; returns (width, height, variance of its grey levels).
fn png_stats(path: &std::path::Path) -> (u32, u32, f64) {
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(path).expect("png file"),
    ));
    let mut reader = decoder.read_info().expect("a valid PNG");
    let mut buf = vec![0; reader.output_buffer_size().expect("size")];
    let info = reader.next_frame(&mut buf).expect("a PNG frame");
    let px = info.color_type.samples();
    let grey: Vec<f64> = buf[..info.buffer_size()]
        .chunks(px)
        .map(|c| c.iter().take(3).map(|&v| v as f64).sum::<f64>() / 3.0)
        .collect();
    let mean = grey.iter().sum::<f64>() / grey.len() as f64;
    let var = grey.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / grey.len() as f64;
    (info.width, info.height, var)
}

#[test]
fn report_matches_the_run_and_exports_csv_and_plots() {
    let scratch = Scratch::new("report");
    let record = scratch.path("paper.mcap");
    let id = unique_run_id("report");
    let out = run_encircle(
        &id,
        &[
            "run",
            "--json",
            "--quiet",
            "--record",
            record.to_str().unwrap(),
        ],
        Duration::from_secs(300),
    );
    assert!(out.status.success(), "{}", text(&out));
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).expect("summary JSON");

    // The same metrics as the run's own summary.
    let plots = scratch.path("plots");
    let out = report(&[
        record.to_str().unwrap(),
        "--format",
        "json",
        "--out",
        plots.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out));
    let rep: serde_json::Value = serde_json::from_slice(&out.stdout).expect("report JSON");
    assert_eq!(rep["truncated"], serde_json::Value::Null);
    assert_eq!(rep["ticks"], 24001);
    for i in 0..3 {
        for key in [
            "settle_radius_s",
            "settle_phidot_s",
            "settle_gap_s",
            "final_radius_error_m",
            "final_phidot_error_rad_s",
            "final_gap_error_rad",
        ] {
            let (a, b) = (
                rep["uavs"][i][key].as_f64().unwrap(),
                summary["uavs"][i][key].as_f64().unwrap(),
            );
            assert!(
                (a - b).abs() <= 1e-12 * b.abs().max(1.0),
                "UAV {i} {key}: report {a}, run {b}"
            );
        }
    }
    assert_eq!(rep["gaps_settle_s"], summary["gaps_settle_s"]);
    assert_eq!(rep["tolerances"], summary["tolerances"]);
    assert_eq!(summary["tolerances"]["gap_rad"], 0.05, "the paper case's");

    // The plots: valid PNGs of the expected size, not blank.
    let files = rep["plots"].as_array().expect("plots");
    let names: Vec<String> = files
        .iter()
        .map(|p| p.as_str().unwrap().rsplit('/').next().unwrap().to_string())
        .collect();
    for want in [
        "xy.png",
        "radius.png",
        "phidot.png",
        "gaps.png",
        "response-0.png",
        "response-1.png",
        "response-2.png",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} among {names:?}");
    }
    for f in files {
        let (w, h, var) = png_stats(std::path::Path::new(f.as_str().unwrap()));
        assert_eq!((w, h), (1024, 768), "{f}");
        assert!(var > 50.0, "{f} is not blank: grey variance {var}");
    }

    // The CSV round-trips: one row per tick, one column set per UAV.
    let out = report(&[record.to_str().unwrap(), "--format", "csv"]);
    assert!(out.status.success(), "{}", text(&out));
    let csv = String::from_utf8_lossy(&out.stdout);
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 1 + 3 * 4 + 3, "{header:?}");
    assert_eq!(header[..5], ["t", "x_0", "y_0", "r_0", "phidot_0"]);
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 24001, "ticks × 1");
    assert!(rows.iter().all(|r| r.len() == header.len()));
    let last = rows.last().unwrap();
    assert!((last[0] - 240.0).abs() < 1e-9);
    for i in 0..3 {
        assert!(
            (last[3 + 4 * i] - 1.5).abs() < 1e-3,
            "final radius of UAV {i}: {}",
            last[3 + 4 * i]
        );
        assert!(
            (last[13 + i] - std::f64::consts::TAU / 3.0).abs() < 5e-3,
            "final gap of UAV {i}"
        );
    }

    // A reader that stops early (`| head -1`) ends the CSV quietly, without a panic.
    let mut child = Command::new(encircle_bin())
        .args(["report", record.to_str().unwrap(), "--format", "csv"])
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("encircle report");
    let mut first = [0u8; 64];
    std::io::Read::read_exact(child.stdout.as_mut().unwrap(), &mut first).expect("a first line");
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("report ends");
    assert!(out.status.success(), "{}", text(&out));
    assert!(!text(&out).contains("panicked"), "{}", text(&out));

    // A record cut in the middle still reports up to the cut, and says it is truncated.
    let bytes = std::fs::read(&record).unwrap();
    let cut = scratch.path("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let out = report(&[cut.to_str().unwrap(), "--no-plots"]);
    let all = text(&out);
    assert!(out.status.success(), "{all}");
    assert!(
        all.contains("truncated") && all.contains("TRUNCATED"),
        "{all}"
    );
    let out = report(&[cut.to_str().unwrap(), "--format", "json", "--no-plots"]);
    let rep: serde_json::Value = serde_json::from_slice(&out.stdout).expect("report JSON");
    let ticks = rep["ticks"].as_u64().unwrap();
    assert!(
        ticks > 1000 && ticks < 24001,
        "reports up to the cut: {ticks} ticks"
    );
    assert!(rep["truncated"].is_string());

    // A reader that stops at once (`| head -0`) ends the text report, not with a panic.
    let mut child = Command::new(encircle_bin())
        .args(["report", "--no-plots", record.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("encircle report");
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("report ends");
    assert!(out.status.success(), "{}", text(&out));
    assert!(!text(&out).contains("panicked"), "{}", text(&out));
}

#[test]
fn a_file_that_is_not_a_record_is_refused_clearly() {
    let scratch = Scratch::new("notmcap");
    let f = scratch.path("notes.txt");
    std::fs::write(&f, "hello, this is not an MCAP file\n").unwrap();
    let out = report(&[f.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(
        text(&out).contains("is not an MCAP record"),
        "{}",
        text(&out)
    );
    let out = report(&[scratch.path("missing.mcap").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(text(&out).contains("missing.mcap"), "{}", text(&out));
}

#[test]
fn scenarios_are_listed_and_the_resolved_scenario_reproduces() {
    let out = Command::new(encircle_bin())
        .arg("scenarios")
        .current_dir(encircle_tests::workspace())
        .output()
        .unwrap();
    let listing = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success());
    assert!(listing.contains("(built-in) paper-lmpc"), "{listing}");
    for f in std::fs::read_dir(encircle_tests::workspace().join("scenarios"))
        .unwrap()
        .flatten()
    {
        let name = f.file_name().to_string_lossy().into_owned();
        assert!(listing.contains(&name), "{name} in {listing}");
    }
    assert!(!listing.contains("INVALID"), "{listing}");

    let scratch = Scratch::new("print");
    let first = Command::new(encircle_bin())
        .args([
            "run",
            "--print-scenario",
            "--set",
            "swarm.gamma=0.3",
            "--duration",
            "60",
        ])
        .output()
        .unwrap();
    assert!(first.status.success());
    let resolved = scratch.path("resolved.toml");
    std::fs::write(&resolved, &first.stdout).unwrap();
    let again = Command::new(encircle_bin())
        .args(["run", resolved.to_str().unwrap(), "--print-scenario"])
        .output()
        .unwrap();
    assert_eq!(
        String::from_utf8_lossy(&first.stdout),
        String::from_utf8_lossy(&again.stdout)
    );
    assert!(String::from_utf8_lossy(&first.stdout).contains("gamma = 0.3"));
}

#[test]
fn progress_is_shown_as_plain_lines_off_a_terminal_and_quiet_turns_it_off() {
    let scratch = Scratch::new("progress");
    let id = unique_run_id("progress");
    let out = run_encircle(
        &id,
        &[
            "run",
            "--duration",
            "30",
            "--record",
            scratch.path("a.mcap").to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("progress: t "),
        "{}",
        text(&out)
    );
    let id = unique_run_id("quiet");
    let out = run_encircle(
        &id,
        &[
            "run",
            "--duration",
            "30",
            "--quiet",
            "--record",
            scratch.path("b.mcap").to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        !String::from_utf8_lossy(&out.stderr).contains("progress:"),
        "{}",
        text(&out)
    );
}

/// Every deadline miss is in the record with its cause (docs/ARCHITECTURE.md §3.8): in
/// lockstep, a 0.15 s `setpoint_delay` on UAV 1 for 1 s and a SIGKILL of agent 2 at 4 s miss
/// only inside their windows, each blamed on its fault; the report ranks them, and the summary
/// counts the same.
#[test]
fn each_miss_is_recorded_with_its_cause_and_the_report_ranks_them() {
    let scratch = Scratch::new("misses");
    let file = scratch.path("scenario.toml");
    std::fs::write(
        &file,
        "name = \"miss-causes\"\n[timing]\nmode = \"lockstep\"\nduration = 6.0\n\
         setpoint_timeout = 0.2\nremoval_timeout = 1.0\n\
         [[fault]]\nat = 1.0\nduration = 1.0\nuav = 1\nkind = \"setpoint_delay\"\ndelay = 0.15\n\
         [[fault]]\nat = 4.0\nuav = 2\nkind = \"agent_crash\"\n",
    )
    .unwrap();
    let record = scratch.path("run.mcap");
    let out = run_encircle(
        &unique_run_id("misses"),
        &[
            "run",
            file.to_str().unwrap(),
            "--json",
            "--quiet",
            "--record",
            record.to_str().unwrap(),
        ],
        Duration::from_secs(300),
    );
    assert!(out.status.success(), "{}", text(&out));
    let summary: encircle_tests::Summary = serde_json::from_slice(&out.stdout).expect("summary");
    let rec = encircle_record::Record::read(&record).expect("record");
    let all = summary.timing.mpc_misses + summary.timing.inner_misses;
    assert_eq!(rec.misses.len() as u64, all, "one /miss per miss");
    assert!(all > 100, "{all}");
    for m in &rec.misses {
        let (want, window) = match m.uav {
            1 => ("setpoint_delay", 1.0..=2.0),
            2 => ("agent_crash", 4.0..=6.0),
            _ => panic!("UAV 0 missed nothing: {m:?}"),
        };
        assert_eq!(
            (m.cause.as_str(), m.fault.as_deref()),
            ("fault", Some(want)),
            "{m:?}"
        );
        assert!(window.contains(&m.t), "{m:?}");
    }
    // The delayed setpoints came, late; the crashed agent's never did.
    assert!(rec
        .misses
        .iter()
        .filter(|m| m.uav == 1)
        .all(|m| m.answered_by.is_some()));
    assert!(rec
        .misses
        .iter()
        .filter(|m| m.uav == 2)
        .all(|m| m.answered_by.is_none()));
    let counted: u64 = summary.miss_causes.iter().map(|c| c.misses).sum();
    assert_eq!(counted, all);

    let out = report(&[record.to_str().unwrap(), "--no-plots"]);
    let shown = text(&out);
    assert!(out.status.success(), "{shown}");
    let line = shown.lines().find(|l| l.trim_start().starts_with("fault "));
    assert!(
        shown.contains(&format!("misses by cause ({all} in /miss):"))
            && line.is_some_and(|l| l.contains("100.0%") && l.contains("setpoint_delay")),
        "{shown}"
    );
}
