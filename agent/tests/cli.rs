//! `cape-agent run` refuses bad input before it touches the network: exit 2 and a message
//! that names the flag, the file or the config key.

#![allow(clippy::unwrap_used)] // test code

use std::path::PathBuf;
use std::process::Command;

fn fleet() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fleet_configs/parking_lot_2car.toml"
    ))
}

fn run(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_cape-agent"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

#[test]
fn robot_keys_go_with_the_robot_body_only_and_must_be_concrete() {
    let f = fleet();
    let f = f.to_str().unwrap();
    let (code, err) = run(&[
        "run",
        "--fleet",
        f,
        "--id",
        "car_1",
        "--robot-pose-key",
        "a/b",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--body robot only"), "{err}");
    let (code, err) = run(&[
        "run",
        "--fleet",
        f,
        "--id",
        "car_1",
        "--body",
        "robot",
        "--robot-cmd-key",
        "robots/*/cmd",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--robot-cmd-key") && err.contains("without wildcards"),
        "{err}"
    );
    let (code, err) = run(&["run", "--fleet", f, "--id", "car_1", "--body", "legs"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("sim, kinematic or robot"), "{err}");
}

#[test]
fn a_zenoh_config_naming_a_missing_certificate_is_refused_with_its_key() {
    let dir = std::env::temp_dir().join(format!("cape-agent-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("robot.json5");
    std::fs::copy(
        concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../fleet_configs/zenoh/secure-robot.json5"
        ),
        &cfg,
    )
    .unwrap();
    let f = fleet();
    let (code, err) = run(&[
        "run",
        "--fleet",
        f.to_str().unwrap(),
        "--id",
        "car_1",
        "--zenoh",
        cfg.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("robot.json5")
            && err.contains("transport/link/tls/root_ca_certificate")
            && err.contains("certs/ca.pem"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The shipped systemd unit runs a command line this binary accepts, with every variable it
/// uses set in the shipped env file.
#[test]
fn the_systemd_unit_runs_a_valid_command_line() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../fleet_configs/systemd");
    let unit = std::fs::read_to_string(format!("{dir}/cape-agent.service")).unwrap();
    let env = std::fs::read_to_string(format!("{dir}/agent.env")).unwrap();
    let vars: std::collections::BTreeMap<&str, &str> = env
        .lines()
        .filter(|l| !l.trim_start().starts_with('#'))
        .filter_map(|l| l.split_once('='))
        .collect();
    let exec = unit
        .lines()
        .find_map(|l| l.strip_prefix("ExecStart="))
        .unwrap();
    let mut args: Vec<String> = exec.split_whitespace().skip(1).map(String::from).collect();
    for a in &mut args {
        if let Some(name) = a.strip_prefix("${").and_then(|r| r.strip_suffix('}')) {
            let value = vars
                .get(name)
                .unwrap_or_else(|| panic!("agent.env lacks {name}"));
            *a = value.to_string();
        }
    }
    // The flags parse; what stops it is the missing fleet file (a bad-input exit, named).
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (code, err) = run(&args);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("/etc/cape/fleet.toml"), "{err}");
}
