//! `replay.html` in headless Chromium (`tests/check_replay.sh`): it loads offline, shows the
//! last step and logs no errors. Skipped, with a message, when chromium is not installed.

mod harness;

use cape_sim::scripted::Script;
use harness::*;
use std::path::Path;
use std::process::Command;

/// Runs the checker on a run folder; false when chromium is missing (the test then skips).
fn check(dir: &Path) -> bool {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/check_replay.sh");
    let out = Command::new("bash")
        .arg(&script)
        .arg(dir)
        .arg(dir.join("replay.png"))
        .output()
        .expect("bash runs");
    let err = String::from_utf8_lossy(&out.stderr);
    if out.status.code() == Some(77) {
        // CI installs chromium and sets this, so there the check cannot pass by skipping.
        assert!(
            std::env::var_os("CAPE_REQUIRE_CHROMIUM").is_none(),
            "CAPE_REQUIRE_CHROMIUM is set but chromium is not installed: {err}"
        );
        eprintln!("skipped: chromium is not installed (apt-get install -y chromium): {err}");
        return false;
    }
    assert!(
        out.status.success(),
        "{}\n{err}",
        String::from_utf8_lossy(&out.stdout)
    );
    assert!(dir.join("replay.png").is_file());
    true
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_replay_of_an_episode_with_decisions_loads_in_chromium() {
    let out = temp_dir("replay");
    let s = Script {
        decision: true,
        ..Script::default()
    };
    run(&scripted_opts(&fixture("open_3car.toml"), all(s), &out))
        .await
        .expect("run");
    let html = std::fs::read_to_string(out.join("replay.html")).expect("replay.html");
    // The utterance carried "<b>" and the report "</script>": escaped, not markup.
    assert!(!html.contains("<b>not</b>"));
    assert!(!html.contains("</script> never"));
    assert!(html.contains("\\u003c/script\\u003e never"));
    check(&out);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_replay_of_a_collision_on_the_parking_lot_loads_in_chromium() {
    let out = temp_dir("replay-crash");
    // Straight lines across the parking lot hit parked cars and curbs.
    run(&scripted_opts(
        &shipped("parking_lot_3car.toml"),
        all(Script::default()),
        &out,
    ))
    .await
    .expect("run");
    let m = metrics(&out);
    assert_eq!(m["success"], false);
    assert!(m["collisions"][0]["b"]
        .as_str()
        .is_some_and(|b| b.starts_with("obstacle:") || b.starts_with("car_")));
    check(&out);
}
