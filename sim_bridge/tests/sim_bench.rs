//! `cape-sim bench`: a tiny suite end to end (real agents in-process, two methods, the
//! table, `--json` and the run folders), an episode that cannot run reported as crashed while
//! the others run, and bad input refused before any episode runs.

mod harness;

use cape_sim::bench::{self, BenchMethod, BenchOptions, EpisodeOutcome};
use harness::*;
use std::process::Command;
use std::time::Duration;

fn cape_sim() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cape-sim"));
    c.env("RUST_LOG", "error");
    c
}

#[test]
fn a_tiny_suite_runs_end_to_end_under_two_methods() {
    let out = temp_dir("bench_tiny");
    let json = out.join("results.json");
    let o = cape_sim()
        .args(["bench"])
        .arg(fixture("tiny_suite.toml"))
        .args(["--method", "planner-only", "--method", "cape", "--json"])
        .arg(&json)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run");
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("suite tiny: 2 episodes per method"),
        "{stdout}"
    );
    for m in ["planner-only", "cape"] {
        let row = stdout
            .lines()
            .find(|l| l.starts_with(m) && !l.starts_with("cape-"))
            .unwrap_or_else(|| panic!("no row for {m}:\n{stdout}"));
        assert!(row.contains(" 100.0 "), "{m}: {row}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("parse");
    assert_eq!(report["suite"], "tiny");
    let methods = report["methods"].as_array().expect("methods");
    assert_eq!(methods.len(), 2);
    for m in methods {
        for key in [
            "method",
            "episodes",
            "sr",
            "sel",
            "collisions_vehicle",
            "collisions_obstacle",
            "timeouts",
            "negotiations_per_episode",
            "decision_ms_mean",
            "tokens_per_episode",
        ] {
            assert!(m.get(key).is_some(), "{key} missing in {m}");
        }
        assert_eq!(m["sr"], 100.0);
        assert_eq!(m["collisions_obstacle"], 0);
        assert!(m["sel"].as_f64().expect("sel") > 50.0, "{m}");
    }
    let episodes = report["episodes"].as_array().expect("episodes");
    assert_eq!(episodes.len(), 4);
    for e in episodes {
        let folder = std::path::PathBuf::from(e["folder"].as_str().expect("folder"));
        assert!(
            folder.join("metrics.json").is_file(),
            "{}",
            folder.display()
        );
        assert!(folder.join("trace.jsonl").is_file(), "{}", folder.display());
        assert_eq!(e["outcome"], "success");
    }
    assert!(out.join("planner-only/lanes/metrics.json").is_file());
    assert!(out.join("fleets/one_exits.toml").is_file());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn an_episode_that_cannot_run_is_reported_and_the_others_still_run() {
    let out = temp_dir("bench_crash");
    let opts = BenchOptions {
        suite: fixture("tiny_suite.toml"),
        methods: vec![BenchMethod::Agent(cape_agent::Method::PlannerOnly)],
        episodes: None,
        seed: None,
        out: out.clone(),
        jobs: 2,
        agent_bin: None,
        deadline: Duration::from_secs(5),
    };
    let prepared = bench::prepare(&opts).expect("prepare");
    // The first episode's fleet file vanishes after the checks: that run fails to start.
    std::fs::remove_file(&prepared.episodes[0].fleet).expect("remove");
    let (_stop, stopped) = tokio::sync::watch::channel(false);
    let mut seen = Vec::new();
    let mut progress = |done: usize, total: usize, r: &bench::EpisodeResult| {
        seen.push((done, total, r.episode.clone()));
    };
    let results = tokio::time::timeout(
        EPISODE,
        bench::run_bench(&opts, &prepared, &mut progress, stopped),
    )
    .await
    .expect("bench timed out");
    assert_eq!(results.len(), 2);
    assert_eq!(results[0].episode, "lanes");
    assert_eq!(results[0].outcome, EpisodeOutcome::Crashed);
    assert!(
        results[0]
            .error
            .as_deref()
            .unwrap_or("")
            .contains("lanes.toml"),
        "{:?}",
        results[0].error
    );
    assert_eq!(results[1].outcome, EpisodeOutcome::Success);
    assert_eq!(seen.len(), 2);
    assert!(seen.iter().all(|(_, total, _)| *total == 2));
    let rows = bench::summarize(&opts.methods, &results);
    assert_eq!((rows[0].sr, rows[0].crashed), (50.0, 1));
}

#[test]
fn bad_input_is_refused_before_any_episode_runs() {
    let dir = temp_dir("bench_bad");
    let suite = |name: &str, body: &str| {
        let p = dir.join(name);
        std::fs::write(
            &p,
            format!(
                "name = \"bad\"\nfleet = {:?}\n{body}",
                fixture("open_2car.toml").display().to_string()
            ),
        )
        .expect("write");
        p
    };
    let run = |args: &[&str], file: &std::path::Path| {
        let out = dir.join("out");
        let o = cape_sim()
            .arg("bench")
            .arg(file)
            .args(args)
            .arg("--out")
            .arg(&out)
            .output()
            .expect("run");
        // Nothing ran: no method folder was made.
        for m in ["cape", "planner-only"] {
            assert!(!out.join(m).exists(), "{m} ran");
        }
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let (code, err) = run(
        &[],
        &suite("g.toml", "generator = \"zigzag\"\nepisodes = 2\n"),
    );
    assert_eq!(code, Some(2));
    assert!(
        err.contains("g.toml:3") && err.contains("unknown generator \"zigzag\""),
        "{err}"
    );

    let tiny = fixture("tiny_suite.toml");
    let (code, err) = run(&["--method", "cape-gpt"], &tiny);
    assert_eq!(code, Some(2));
    assert!(err.contains("unknown method \"cape-gpt\""), "{err}");

    // cape-llm with a fleet that names no endpoint: refused, saying what is missing.
    let (code, err) = run(&["--method", "cape", "--method", "cape-llm"], &tiny);
    assert_eq!(code, Some(2));
    assert!(
        err.contains("cape-llm") && err.contains("[language.openai]"),
        "{err}"
    );

    // An impossible episode: two starts whose footprints overlap (the simulator's check).
    let (code, err) = run(
        &[],
        &suite(
            "o.toml",
            "[[episode]]\nname = \"overlap\"\nagents = [{id = \"a\", start = [600, 600, 0], goal = \"P1\"}, {id = \"b\", start = [700, 650, 0], goal = \"P2\"}]\n",
        ),
    );
    assert_eq!(code, Some(2));
    assert!(err.contains("o.toml:3") && err.contains("overlap"), "{err}");
    assert!(err.contains("start footprint touches agent \"a\""), "{err}");

    let (code, err) = run(&[], &dir.join("missing.toml"));
    assert_eq!(code, Some(2));
    assert!(
        err.contains("missing.toml") && err.contains("cannot read suite"),
        "{err}"
    );
}
