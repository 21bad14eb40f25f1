//! `cape-plan` end to end: the JSON outputs of DESIGN §12 against golden files, and the exit
//! codes for bad input. The scene gives its candidates, so no planning randomness enters the
//! goldens. `UPDATE_GOLDEN=1 cargo test -p cape-planner --test cli` rewrites them.

use std::path::{Path, PathBuf};
use std::process::Command;

fn dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden/cli")
}

fn cape_plan(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cape-plan"))
        .args(args)
        .output()
        .expect("run cape-plan")
}

fn golden(name: &str, actual: &str) {
    let path = dir().join(name);
    if std::env::var_os("UPDATE_GOLDEN").is_some() {
        std::fs::write(&path, actual).expect("write golden");
        return;
    }
    let expected = std::fs::read_to_string(&path).expect("golden file (UPDATE_GOLDEN=1 makes it)");
    let want: serde_json::Value = serde_json::from_str(&expected).expect("golden is JSON");
    let got: serde_json::Value = serde_json::from_str(actual).expect("output is JSON");
    assert_eq!(
        got,
        want,
        "{} differs from the output:\n{actual}",
        path.display()
    );
}

#[test]
fn plan_json_matches_golden() {
    let scene = dir().join("given.json");
    let out = cape_plan(&["plan", scene.to_str().unwrap(), "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    golden("plan.json", &text);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["candidates"][0]["index"], 0);
    assert_eq!(v["predicted"][0]["id"], "car_2");
}

#[test]
fn edit_json_matches_golden() {
    let scene = dir().join("given.json");
    let program = dir().join("wait.dsl");
    let out = cape_plan(&[
        "edit",
        scene.to_str().unwrap(),
        program.to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    golden("edit.json", &text);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let lines = v["lines"].as_array().unwrap();
    assert_eq!(lines[0]["status"], "accepted");
    assert!(lines.iter().any(|l| l["reason"]
        .as_str()
        .is_some_and(|r| r.contains("parked_car_1"))));
    assert!(lines.iter().any(|l| l["reason"]
        .as_str()
        .is_some_and(|r| r.contains("unknown operation"))));
}

#[test]
fn edit_reads_standard_input() {
    use std::io::Write;
    let scene = dir().join("given.json");
    let mut child = Command::new(env!("CARGO_BIN_EXE_cape-plan"))
        .args(["edit", scene.to_str().unwrap(), "-"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    child
        .stdin
        .take()
        .unwrap()
        .write_all(b"select_path(0, 'car_1')\n")
        .unwrap();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("1 of 1 lines accepted"));
}

#[test]
fn bad_scene_exits_2_naming_file_and_line() {
    let tmp = std::env::temp_dir().join(format!("cape-plan-bad-{}.json", std::process::id()));
    std::fs::write(
        &tmp,
        "{\n  \"map\": \"nowhere.toml\",\n  \"agent\": {\"id\": \"car_1\", \"pose\": [0, 0, 0], \"goal\": \"1\"},\n  \"peers\": [],\n  \"colour\": 3\n}\n",
    )
    .unwrap();
    let out = cape_plan(&["plan", tmp.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(tmp.file_name().unwrap().to_str().unwrap()),
        "{err}"
    );
    assert!(
        err.contains(":5") || err.contains("line 5"),
        "names the line: {err}"
    );
    assert!(err.contains("colour"), "names the key: {err}");
    let _ = std::fs::remove_file(&tmp);
}

#[test]
fn missing_program_exits_2() {
    let scene = dir().join("given.json");
    let out = cape_plan(&["edit", scene.to_str().unwrap(), "/nonexistent/p.dsl"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/p.dsl"));
}
