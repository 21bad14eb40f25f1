//! `cape-sim bench`: a tiny suite end to end (real agents in-process, two methods, the
//! table, `--json` and the run folders), an episode that cannot run reported as crashed while
//! the others run, bad input refused before any episode runs, and `cape-llm` against a
//! mocked LLM (a real HTTP server on 127.0.0.1) with its tokens in the table.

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

/// A scripted stand-in for a model: answers each step from the `Task: … for <id>.` line
/// its prompt starts with.
fn scripted_llm(req: &wiremock::Request) -> wiremock::ResponseTemplate {
    let body: serde_json::Value = serde_json::from_slice(&req.body).unwrap_or_default();
    let content = &body["messages"][1]["content"];
    let text = content
        .as_str()
        .or_else(|| content[0]["text"].as_str())
        .unwrap_or_default();
    let (task, me) = cape_negotiation::openai::prompts::task_line(text).unwrap_or_default();
    let answer = match task {
        "negotiation utterance" => {
            "Driving straight ahead in my lane; no need to wait.".to_string()
        }
        "goal inference" => "car_1: P1 (0.9)\ncar_2: P2 (0.9)".to_string(),
        "instruction" => "Go; the other vehicle keeps its lane.".to_string(),
        _ => format!("select_path(0, \"{me}\")"),
    };
    wiremock::ResponseTemplate::new(200).set_body_json(serde_json::json!({
        "choices": [{"index": 0, "message": {"role": "assistant", "content": answer}}],
        "usage": {"prompt_tokens": 700, "completion_tokens": 20}
    }))
}

#[test]
fn cape_llm_runs_against_the_configured_endpoint_and_counts_tokens() {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a runtime");
    // The server runs on its own thread; the runtime only drives set-up and inspection.
    let server = rt.block_on(wiremock::MockServer::start());
    rt.block_on(
        wiremock::Mock::given(wiremock::matchers::method("POST"))
            .respond_with(scripted_llm)
            .mount(&server),
    );
    let dir = temp_dir("bench_llm");
    std::fs::copy(fixture("open_lot.toml"), dir.join("open_lot.toml")).expect("map");
    let fleet = std::fs::read_to_string(fixture("open_2car.toml")).expect("fleet");
    std::fs::write(
        dir.join("open_llm.toml"),
        format!(
            "{fleet}\n[language]\nbackend = \"offline\"\n[language.openai]\n\
             base_url = \"{}/v1\"\nmodel = \"scripted\"\ntimeout_s = 10\n",
            server.uri()
        ),
    )
    .expect("fleet file");
    let suite = dir.join("llm_suite.toml");
    std::fs::write(
        &suite,
        "name = \"llm\"\nfleet = \"open_llm.toml\"\n\n[[episode]]\nname = \"lanes\"\n\
         agents = [\n  { id = \"car_1\", start = [600, 600, 0], goal = \"P1\" },\n  \
         { id = \"car_2\", start = [600, 1000, 0], goal = \"P2\" },\n]\n",
    )
    .expect("suite file");
    let json = dir.join("results.json");
    let o = cape_sim()
        .arg("bench")
        .arg(&suite)
        .args(["--method", "cape-llm", "--json"])
        .arg(&json)
        .arg("--out")
        .arg(dir.join("out"))
        .output()
        .expect("run");
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{stdout}\n{stderr}");
    let row = stdout
        .lines()
        .find(|l| l.starts_with("cape-llm"))
        .unwrap_or_else(|| panic!("no cape-llm row:\n{stdout}"));
    assert!(row.contains(" 100.0 "), "{row}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("json")).expect("parse");
    let m = &report["methods"][0];
    assert_eq!(m["method"], "cape-llm");
    let tokens = m["tokens_per_episode"].as_f64().expect("tokens");
    let requests = rt
        .block_on(server.received_requests())
        .expect("recorded")
        .len();
    assert!(
        requests >= 2,
        "the agents asked the model ({requests} requests)"
    );
    // Every answer used 720 tokens, and each vehicle's count is in the episode's total.
    assert_eq!(tokens, 720.0 * requests as f64, "{row}");
}
