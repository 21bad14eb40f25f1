//! The `cape-sim` command line: exit codes and messages for bad input, `check`, and a whole
//! `run` with scripted agents as child processes.

mod harness;

use harness::*;
use std::process::Command;

fn cape_sim() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cape-sim"));
    c.env("RUST_LOG", "error");
    c
}

#[test]
fn a_bad_fleet_file_exits_2_naming_file_line_and_key() {
    let f = fixture("bad_key.toml");
    let out = cape_sim()
        .arg("run")
        .arg(&f)
        .arg("--out")
        .arg(temp_dir("badkey"))
        .output()
        .expect("run");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad_key.toml:18"), "{err}");
    assert!(err.contains("colour"), "{err}");
    assert!(err.contains("car_1"), "{err}");
}

fn with_agents(label: &str, agents: &str) -> std::path::PathBuf {
    let dir = temp_dir(label);
    std::fs::copy(fixture("open_lot.toml"), dir.join("open_lot.toml")).expect("map");
    let head = std::fs::read_to_string(fixture("open_2car.toml")).expect("fleet");
    let cut = head.find("[[agent]]").expect("agents");
    let text = format!("{}{agents}", &head[..cut]);
    let path = dir.join("fleet.toml");
    std::fs::write(&path, text).expect("write");
    path
}

#[test]
fn refused_fleets_say_why_before_anything_starts() {
    let cases = [
        (
            "unknown place",
            "[[agent]]\nid = \"car_1\"\nstart = \"nowhere\"\ngoal = \"P1\"\n",
            vec!["fleet.toml:", "car_1", "start", "unknown place \"nowhere\""],
        ),
        (
            "inside an obstacle",
            "[[agent]]\nid = \"car_1\"\nstart = [2000, 1500, 0]\ngoal = \"P1\"\n",
            vec!["car_1", "start", "inside obstacle \"pillar\""],
        ),
        (
            "footprint touches an obstacle",
            "[[agent]]\nid = \"car_1\"\nstart = [1800, 1500, 0]\ngoal = \"P1\"\n",
            vec![
                "fleet.toml:",
                "car_1",
                "key start",
                "touches obstacle \"pillar\"",
            ],
        ),
        (
            "starts touching",
            "[[agent]]\nid = \"car_1\"\nstart = [600, 600, 0]\ngoal = \"P1\"\n\
             [[agent]]\nid = \"car_2\"\nstart = [900, 650, 0]\ngoal = \"P2\"\n",
            vec![
                "fleet.toml:",
                "car_2",
                "key start",
                "touches agent \"car_1\"'s start",
            ],
        ),
    ];
    for (i, (what, agents, needles)) in cases.iter().enumerate() {
        let fleet = with_agents(&format!("refuse{i}"), agents);
        let runs = temp_dir("runs");
        let out = cape_sim()
            .current_dir(&runs)
            .arg("run")
            .arg(&fleet)
            .arg("--scripted")
            .output()
            .expect("run");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{what}: {err}");
        for n in needles {
            assert!(err.contains(n), "{what}: missing {n:?} in {err}");
        }
        // Refused before anything started: no run folder.
        assert!(!runs.join("runs").exists(), "{what}");
        // `check` says the same.
        let c = cape_sim().arg("check").arg(&fleet).output().expect("check");
        assert_eq!(c.status.code(), Some(2), "{what}");
    }
}

#[test]
fn check_accepts_the_shipped_fleets() {
    for name in [
        "parking_lot_2car.toml",
        "parking_lot_3car.toml",
        "parking_lot_6car.toml",
    ] {
        let out = cape_sim()
            .arg("check")
            .arg(shipped(name))
            .output()
            .expect("check");
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(String::from_utf8_lossy(&out.stdout).contains("ok"));
    }
}

#[test]
fn run_writes_the_folder_and_prints_the_summary() {
    let runs = temp_dir("cli-run");
    let out = cape_sim()
        .current_dir(&runs)
        .arg("run")
        .arg(fixture("open_3car.toml"))
        .arg("--scripted")
        .arg("--agent-bin")
        .arg(env!("CARGO_BIN_EXE_cape-scripted-agent"))
        .arg("--seed")
        .arg("3")
        .output()
        .expect("run");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("success"), "{stdout}");
    assert!(stdout.contains("car_3    exited"), "{stdout}");
    let folder = runs.join("runs/open-seed3");
    assert!(stdout.contains("run folder: runs/open-seed3"), "{stdout}");
    assert_eq!(metrics(&folder)["seed"], 3);
    // Not a terminal: no status line on stderr.
    assert!(!String::from_utf8_lossy(&out.stderr).contains("step 1/"));
    // A second run with the same seed gets its own folder.
    let again = cape_sim()
        .current_dir(&runs)
        .arg("run")
        .arg(fixture("open_3car.toml"))
        .arg("--scripted")
        .arg("--in-process")
        .arg("--seed")
        .arg("3")
        .output()
        .expect("run");
    assert!(again.status.success());
    assert!(runs.join("runs/open-seed3-2/metrics.json").is_file());
    assert_eq!(
        std::fs::read_to_string(folder.join("trace.jsonl")).unwrap(),
        std::fs::read_to_string(runs.join("runs/open-seed3-2/trace.jsonl")).unwrap(),
        "multi-process and in-process give the same trace"
    );
}

#[test]
fn render_draws_the_context_and_the_trajectory_view() {
    let dir = temp_dir("render");
    let map = std::fs::canonicalize(shipped("maps/parking_lot.toml")).expect("map");
    let scene = dir.join("seen.json");
    std::fs::write(
        &scene,
        format!(
            r#"{{"map": {map:?},
  "agent": {{"id": "car_1", "pose": [1200, 905, 0], "goal": "4"}},
  "peers": [{{"id": "car_2", "pose": [2500, 905, 180], "goal": "1",
              "history": [[3100, 1500, -90], [3150, 1100, -80], [2900, 905, 180]]}}]}}"#
        ),
    )
    .expect("scene");
    let render = |args: &[&str], file: &std::path::Path, png: &std::path::Path| {
        let o = cape_sim()
            .arg("render")
            .arg(file)
            .arg("--png")
            .arg(png)
            .args(args)
            .output()
            .expect("run");
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let pngs: Vec<Vec<u8>> = [
        (vec![], shipped("parking_lot_2car.toml")),
        (vec![], scene.clone()),
        (vec!["--view", "trajectory", "--of", "car_2"], scene.clone()),
        (vec!["--view", "trajectory", "--of", "car_2"], scene.clone()),
    ]
    .iter()
    .enumerate()
    .map(|(i, (args, file))| {
        let png = dir.join(format!("{i}.png"));
        let (code, err) = render(args, file, &png);
        assert_eq!(code, Some(0), "{args:?}: {err}");
        let bytes = std::fs::read(&png).expect("png written");
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{args:?}");
        bytes
    })
    .collect();
    assert_ne!(pngs[1], pngs[2], "the trajectory view is another picture");
    assert_eq!(pngs[2], pngs[3], "drawing is deterministic");

    let png = dir.join("x.png");
    let (code, err) = render(&["--view", "trajectory", "--of", "car_9"], &scene, &png);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("no peer \"car_9\"") && err.contains("car_2"),
        "{err}"
    );
    let (code, err) = render(
        &["--view", "trajectory", "--of", "car_2"],
        &shipped("parking_lot_2car.toml"),
        &png,
    );
    assert_eq!(code, Some(2));
    assert!(err.contains("needs a scene file"), "{err}");
    let (code, err) = render(&["--view", "trajectory"], &scene, &png);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--of"), "{err}");
    assert!(!png.exists(), "nothing written on bad input");
}
