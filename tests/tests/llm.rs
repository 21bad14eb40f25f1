//! CaPE with the `openai` backend against a mocked LLM: a real HTTP server (wiremock) on
//! 127.0.0.1 standing in for the model, the agent's real client talking to it.
//!
//! - One CaPE round: a canned program is parsed, verified (its unsafe and foreign lines
//!   dropped) and applied; a failing server ends in the offline fallback, logged; a model
//!   answering garbage to every step still ends in a verified path.
//! - One whole episode in-process: two agents over Zenoh whose four language steps all go to
//!   the mock, which answers like a small scripted model; both arrive, nothing collides, and
//!   the decision log and the reports show the model's work and its tokens.

use cape_agent::cape::{plan_round, RoundSettings, Snapshot};
use cape_agent::{Languages, Method};
use cape_negotiation::backend::{Goal, PeerTrack, Spoken};
use cape_negotiation::openai::prompts::task_line;
use cape_planner::collision::World;
use cape_planner::dsl::LineStatus;
use cape_planner::fleet::Fleet;
use cape_tests::{fleet_configs, InProcessFleet};
use std::time::Duration;
use wiremock::matchers::method;
use wiremock::{Mock, MockServer, Request, ResponseTemplate};

const EPISODE: Duration = Duration::from_secs(300);

/// A chat completion with `text` and a usage of 1,000 + 50 tokens.
fn completion(text: &str) -> ResponseTemplate {
    ResponseTemplate::new(200).set_body_json(serde_json::json!({
        "choices": [{"index": 0, "message": {"role": "assistant", "content": text}}],
        "usage": {"prompt_tokens": 1000, "completion_tokens": 50}
    }))
}

/// The user text of a request (a string, or the first text part).
fn user_text(req: &Request) -> String {
    let body: serde_json::Value = serde_json::from_slice(&req.body).unwrap_or_default();
    let content = &body["messages"][1]["content"];
    content
        .as_str()
        .or_else(|| content[0]["text"].as_str())
        .unwrap_or_default()
        .to_string()
}

/// The `Task: … for <id>.` line every prompt starts with: (task, id).
fn task_of(req: &Request) -> (String, String) {
    let text = user_text(req);
    let (task, id) = task_line(&text).unwrap_or_default();
    (task.to_string(), id.to_string())
}

/// The tasks of every request the server got, in order.
async fn tasks_asked(server: &MockServer) -> Vec<String> {
    server
        .received_requests()
        .await
        .expect("recorded")
        .iter()
        .map(|r| task_of(r).0)
        .collect()
}

/// The parking lot fleet with the given agents and every language step on the mock.
fn llm_fleet(endpoint: &str, agents: &str, images: bool) -> Fleet {
    let path = fleet_configs().join("parking_lot_2car.toml");
    let mut text = std::fs::read_to_string(&path).expect("fleet file");
    text = text.replace("step_hz = 5 ", "step_hz = 20 ");
    let cut = text.find("[language]").expect("a language table");
    text.truncate(cut);
    text.push_str(&format!(
        "[language]\nbackend = \"openai\"\n\n[language.openai]\nbase_url = \"{endpoint}/v1\"\n\
         model = \"scripted\"\napi_key_env = \"CAPE_TEST_LLM_KEY\"\ntimeout_s = 10\n\
         max_retries = 1\nimages = {images}\n\n{agents}"
    ));
    Fleet::from_toml_str(&text, "llm.toml", &fleet_configs()).expect("valid fleet")
}

const HEAD_ON: &str = "[[agent]]\nid = \"car_1\"\nstart = [1200, 905, 0]\ngoal = \"4\"\n\n\
                       [[agent]]\nid = \"car_2\"\nstart = [2800, 905, 180]\ngoal = \"1\"\n";

/// car_1's view of the head-on start: car_2 ahead in the aisle, having said it will wait.
fn head_on_snapshot(fleet: &Fleet) -> Snapshot {
    let me = fleet.agent("car_1").expect("car_1");
    let peer = fleet.agent("car_2").expect("car_2");
    let goal = fleet.map.place("4").expect("spot 4");
    Snapshot {
        me: "car_1".into(),
        my_pose: me.start_pose,
        my_history: vec![me.start_pose],
        my_goal: Some(Goal {
            pose: goal.pose,
            place: Some("4".into()),
        }),
        peers: vec![PeerTrack {
            id: "car_2".into(),
            pose: peer.start_pose,
            history: vec![peer.start_pose],
        }],
        members: vec!["car_1".into(), "car_2".into()],
        round: 0,
        utterances: vec![Spoken {
            speaker: "car_2".into(),
            round: 0,
            text: "Heading to the far left; I will wait for you to pass.".into(),
        }],
        obstacles: vec![],
    }
}

fn settings() -> RoundSettings {
    RoundSettings {
        method: Method::Cape,
        k: 3,
        seed: 7,
        ahead: None,
    }
}

/// A mock server answering every request with `respond`.
async fn mock(respond: impl wiremock::Respond + 'static) -> MockServer {
    let server = MockServer::start().await;
    Mock::given(method("POST"))
        .respond_with(respond)
        .mount(&server)
        .await;
    server
}

/// car_1's CaPE round at the head-on start, every step on `server`; the world comes back
/// for checks.
async fn head_on_round(server: &MockServer, images: bool) -> (cape_agent::cape::RoundPlan, World) {
    let fleet = llm_fleet(&server.uri(), HEAD_ON, images);
    let world = World::new(&fleet.map, fleet.vehicle);
    let langs = Languages::from_config(&fleet.language).expect("languages");
    let snap = head_on_snapshot(&fleet);
    tokio::task::spawn_blocking(move || {
        let plan = plan_round(&world, &snap, &langs, settings());
        (plan, world)
    })
    .await
    .expect("the round")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_canned_program_is_verified_and_applied() {
    let server = mock(|req: &Request| match task_of(req).0.as_str() {
        "goal inference" => completion("car_2: 1 (0.9)"),
        "instruction" => completion("Go first; car_2 waits for you."),
        _ => completion(
            "```python\nselect_path(0, \"car_1\")\nwait(1, 2, \"car_1\")\n\
             modify_translation(2, 0, -5000, \"car_1\")\nwait(1, 3, \"car_2\")\n```",
        ),
    })
    .await;
    let (plan, _) = head_on_round(&server, true).await;

    let program = plan.backends.program.as_ref().expect("a program record");
    assert_eq!(program.backend, "openai");
    assert_eq!(program.fallback, None);
    assert_eq!(program.model.as_deref(), Some("scripted"));
    assert_eq!(program.tokens, Some(1050));
    assert_eq!(
        plan.inferred[0]
            .goal
            .as_ref()
            .and_then(|g| g.place.as_deref()),
        Some("1")
    );
    assert_eq!(plan.instruction, "Go first; car_2 waits for you.");
    let statuses: Vec<(String, LineStatus)> = plan
        .report
        .lines
        .iter()
        .map(|l| (l.text.clone(), l.status))
        .collect();
    assert_eq!(
        statuses.iter().map(|(_, s)| *s).collect::<Vec<_>>(),
        [
            LineStatus::Accepted,
            LineStatus::Accepted,
            LineStatus::Rejected,
            LineStatus::Rejected
        ],
        "{statuses:?}"
    );
    let reasons: Vec<String> = plan
        .report
        .lines
        .iter()
        .filter_map(|l| l.reason.clone())
        .collect();
    assert!(
        reasons[1].contains("car_2"),
        "the foreign line names the other agent: {reasons:?}"
    );
    assert_eq!(plan.report.selected, 0);
    // The accepted wait: waypoint 1 is held two more steps.
    assert_eq!(plan.report.timeline[1], plan.report.timeline[2]);
    assert_eq!(plan.report.timeline[2], plan.report.timeline[3]);
    assert!(plan.report.obstacle_violations.is_empty());
    // Goal, instruction and program went to the model (the round has no utterance step).
    assert_eq!(
        tasks_asked(&server).await,
        ["goal inference", "instruction", "DSL program"]
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failing_model_falls_back_to_offline_and_says_so() {
    let server = mock(ResponseTemplate::new(500).set_body_string("out of memory")).await;
    let (plan, _) = head_on_round(&server, false).await;
    for (step, record) in [
        ("goal", &plan.backends.goal),
        ("instruction", &plan.backends.instruction),
        ("program", &plan.backends.program),
    ] {
        let r = record.as_ref().expect("a record");
        assert_eq!(r.backend, "offline", "{step}");
        let why = r.fallback.as_deref().unwrap_or_default();
        assert!(
            why.starts_with("openai: ")
                && why.contains("HTTP 500")
                && why.contains("out of memory"),
            "{step}: {why}"
        );
    }
    assert!(plan.report.verified);
    assert!(plan.report.accepted() >= 1, "the offline program was used");
    assert!(plan.timeline.len() > 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_from_the_model_still_ends_in_a_verified_path() {
    let mut garbage = String::from("As an AI language model, here is my plan:\n");
    for i in 0..3000 {
        garbage.push_str(&format!(
            "select_path({i}, \"car_2\")\nmodify_translation({i}, 1e300, -1e300, \"car_1\")\n\
             import os; os.system('rm -rf /')\nwait(-5, 99999999999, car_1)\n"
        ));
    }
    let server = mock(completion(&garbage)).await;
    let (plan, world) = head_on_round(&server, true).await;
    let goal = plan.backends.goal.as_ref().expect("goal record");
    assert!(
        goal.fallback.is_some(),
        "no place in the garbage: offline stood in"
    );
    assert!(plan.report.verified);
    assert!(
        plan.report.lines.len() <= 64,
        "{} lines",
        plan.report.lines.len()
    );
    for l in &plan.report.lines {
        if l.status == LineStatus::Accepted {
            assert!(
                !l.text.contains("car_2") && !l.text.contains("1e300"),
                "{}",
                l.text
            );
        }
    }
    assert!(plan.report.obstacle_violations.is_empty());
    for w in plan.timeline.windows(2) {
        assert!(
            world.step_is_safe(&w[0], &w[1]),
            "{:?} -> {:?} is unsafe",
            w[0],
            w[1]
        );
    }
}

/// The scripted model of the whole-episode test: answers each step from its `Task:` line
/// (car_1 goes, car_2 waits two steps at the start of each plan).
fn scripted(req: &Request) -> ResponseTemplate {
    let (task, me) = task_of(req);
    match task.as_str() {
        "negotiation utterance" => completion("Heading across the lot; I will keep to my side."),
        "goal inference" => completion("car_1: 1 (0.9)\ncar_2: 4 (0.9)"),
        "instruction" if me == "car_1" => completion("Go first; car_2 waits for you."),
        "instruction" => completion("Wait for car_1 to pass, then go."),
        "DSL program" if me == "car_1" => completion("select_path(0, \"car_1\")"),
        "DSL program" => completion("select_path(0, \"car_2\")\nwait(0, 2, \"car_2\")"),
        _ => ResponseTemplate::new(400).set_body_string(format!("unknown task {task:?}")),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_whole_episode_with_the_mocked_llm() {
    let server = mock(scripted).await;
    // Back to back in the north aisle, 600 apart (within the trigger radius): car_1 drives
    // west to spot 1, car_2 east to spot 4. The scripted model is no planner: its programs
    // take the shortest candidate, which is right here; the test is of the pipeline.
    let fleet = llm_fleet(
        &server.uri(),
        "[[agent]]\nid = \"car_1\"\nstart = [1900, 905, 180]\ngoal = \"1\"\n\n\
         [[agent]]\nid = \"car_2\"\nstart = [2500, 905, 0]\ngoal = \"4\"\n",
        true,
    );
    let separation = fleet.vehicle.separation;
    let run = InProcessFleet::start(fleet, &[], Method::Cape).await;
    run.wait_for_goals(&["car_1", "car_2"], EPISODE).await;
    let decisions = run.observer.with(|s| s.decisions.clone());
    // Where the bodies truly stood (a pose heard late would pair with a later one).
    let gap = run.closest_approach().map_or(f64::INFINITY, |a| a.gap);
    let reports = run.stop().await;

    assert!(gap >= separation * 0.5, "vehicles came within {gap:.1}");
    for id in ["car_1", "car_2"] {
        let by_model: Vec<_> = decisions
            .iter()
            .filter(|d| d.id.as_str() == id && d.session.is_some())
            .filter(|d| {
                d.backend
                    .program
                    .as_ref()
                    .is_some_and(|p| p.backend == "openai" && p.fallback.is_none())
            })
            .collect();
        assert!(
            !by_model.is_empty(),
            "{id} negotiated and ran the model's program"
        );
        for d in &by_model {
            assert!(
                d.program.contains(&format!("select_path(0, \"{id}\")")),
                "{id}: {}",
                d.program
            );
            assert!(
                d.utterances
                    .iter()
                    .any(|u| u.text.contains("keep to my side")),
                "the utterances were the model's"
            );
        }
        assert!(
            by_model.iter().any(|d| d
                .backend
                .utterance
                .as_ref()
                .is_some_and(|u| u.backend == "openai" && u.tokens == Some(1050))),
            "{id}'s decision names who wrote its utterance, with the tokens"
        );
        let r = &reports[id];
        assert!(r.negotiations >= 1);
        assert!(r.tokens >= 1050, "{id} counted its tokens: {}", r.tokens);
    }
    let tasks: std::collections::BTreeSet<String> =
        tasks_asked(&server).await.into_iter().collect();
    for t in [
        "negotiation utterance",
        "goal inference",
        "instruction",
        "DSL program",
    ] {
        assert!(
            tasks.contains(t),
            "the model was asked for the {t}: {tasks:?}"
        );
    }
}
