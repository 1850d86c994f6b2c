//! The error texts of `bench` as a user sees them: `error: ` once, in front, and the
//! OS reason once, for every command that opens a CAN interface (an interface name that
//! exists on no host, so the open fails the same way with or without kernel CAN) and
//! for a missing campaign file. Exit status 2, as bench/src/main.rs returns for errors.

use std::process::{Command, Stdio};

const BENCH: &str = env!("CARGO_BIN_EXE_bench");

/// Names no host has (at most 15 characters, so the kernel checks the name, not its
/// length); two, as the gateway and the rig refuse one interface for both branches.
const MISSING_IFACE: &str = "nosuchcan7";
const OTHER_MISSING_IFACE: &str = "nosuchcan8";

fn failing(args: &[&str]) -> String {
    let out = Command::new(BENCH)
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdin(Stdio::null())
        .output()
        .expect("run bench");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "bench {args:?}: {stderr}");
    assert!(stderr.starts_with("error: "), "bench {args:?}: {stderr}");
    assert_eq!(
        stderr.matches("error:").count(),
        1,
        "bench {args:?}: {stderr}"
    );
    stderr
}

#[test]
fn a_missing_interface_is_named_once_with_the_os_reason_once() {
    let script = "../fault-scripts/examples/c1_cut.toml";
    let cases: [&[&str]; 4] = [
        &["ecu", "vdc", "--can", MISSING_IFACE, "--duration", "0.1"],
        &["rig", "plant", "--can", MISSING_IFACE, "--duration", "0.1"],
        &[
            "gateway",
            "--b1",
            MISSING_IFACE,
            "--b2",
            OTHER_MISSING_IFACE,
            "--script",
            script,
            "--duration",
            "0.1",
        ],
        &["run", "--b1", MISSING_IFACE, "--b2", OTHER_MISSING_IFACE],
    ];
    for args in cases {
        let stderr = failing(args);
        assert!(
            stderr.contains(MISSING_IFACE) || stderr.contains(OTHER_MISSING_IFACE),
            "bench {args:?}: names the interface: {stderr}"
        );
        assert_eq!(
            stderr.matches("(os error").count(),
            1,
            "bench {args:?}: the OS reason once: {stderr}"
        );
    }
}

#[test]
fn a_missing_campaign_file_is_named() {
    let stderr = failing(&["campaign", "no/such/campaign.toml"]);
    assert!(stderr.contains("no/such/campaign.toml"), "{stderr}");
}

#[test]
fn a_missing_parameter_or_dbc_file_gives_its_os_reason_once() {
    let cases: [&[&str]; 4] = [
        &["plant", "run", "--vehicle", "no/such/vehicle.toml"],
        &["ecu", "sim", "--abs-params", "no/such/abs.toml"],
        &["rig", "plant", "--sim", "--dbc", "no/such/bench.dbc"],
        &["dbc", "decode", "no/such/bench.dbc"],
    ];
    for args in cases {
        let stderr = failing(args);
        assert!(stderr.contains("no/such/"), "bench {args:?}: {stderr}");
        assert_eq!(
            stderr.matches("(os error").count(),
            1,
            "bench {args:?}: the OS reason once: {stderr}"
        );
    }
}

#[test]
fn a_dbc_syntax_error_says_error_once_before_its_position() {
    let dir = std::env::temp_dir().join(format!("cli_errors_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let file = dir.join("bad.dbc");
    std::fs::write(&file, "VERSION \"\"\nBO_ 1 M: 8 X\nBO_ x\n").expect("write bad.dbc");
    let path = file.to_str().expect("UTF-8 path");
    let cases: [&[&str]; 3] = [
        &["dbc", "dump", path],
        &["ecu", "sim", "--dbc", path],
        &["rig", "plant", "--sim", "--dbc", path],
    ];
    for args in cases {
        let stderr = failing(args);
        assert!(
            stderr.contains(&format!("{path}:3:5: expected message id")),
            "bench {args:?}: the position, then the message: {stderr}"
        );
        assert!(
            stderr.contains("  | BO_ x"),
            "bench {args:?}: the source line: {stderr}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_vehicle_that_makes_the_model_diverge_is_an_error_in_open_and_closed_loop() {
    let dir = std::env::temp_dir().join(format!("cli_errors_diverge_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let shipped = std::fs::read_to_string("../rt-plant/data/bmw_320i.toml").unwrap();
    let absurd = shipped.replace("wheel_radius_m = 0.344", "wheel_radius_m = 1e300");
    assert_ne!(
        absurd, shipped,
        "no wheel_radius_m = 0.344 in the shipped vehicle"
    );
    let path = dir.join("absurd.toml");
    std::fs::write(&path, absurd).unwrap();
    let path = path.to_str().unwrap();
    for args in [
        &["plant", "run", "--vehicle", path][..],
        &["ecu", "sim", "--vehicle", path][..],
    ] {
        let stderr = failing(args);
        assert!(
            stderr.starts_with("error: the model diverged at t = "),
            "{args:?}: {stderr}"
        );
    }
    std::fs::remove_dir_all(&dir).ok();
}
