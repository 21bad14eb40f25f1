//! The `openai` backend (the negotiation crate's prompts over the agent's HTTP client)
//! against a mocked LLM: a real HTTP server (wiremock) on 127.0.0.1 that the real client
//! talks to. What is asserted: the request (model, messages, a PNG
//! data URL that decodes, the candidate paths in the prompt, the bearer key), that answers
//! are read (fences, prose, labels), token usage, and that garbage, HTTP 500, 429 and a slow
//! answer each end in a [`BackendError`] within the step's deadline.

use base64::Engine as _;
use cape_agent::llm::HttpChat;
use cape_negotiation::backend::{
    BackendError, Goal, GoalContext, InstructionContext, LanguageBackend, PeerTrack,
    ProgramContext, Situation, Spoken, UtteranceContext,
};
use cape_negotiation::openai::OpenAiBackend;
use cape_planner::collision::World;
use cape_planner::fleet::OpenAiConfig;
use cape_planner::geom::{Pose, VehicleParams};
use cape_planner::map::Map;
use cape_planner::render::Pixmap;
use std::sync::Arc;
use std::time::{Duration, Instant};
use wiremock::matchers::{method, path};
use wiremock::{Mock, MockServer, Request, ResponseTemplate};

/// The mock server runs on its own thread; the runtime only drives the set-up calls, so
/// the blocking client is called from the test's own thread.
struct Mocked {
    rt: tokio::runtime::Runtime,
    server: MockServer,
}

impl Mocked {
    fn start() -> Mocked {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("a runtime");
        let server = rt.block_on(MockServer::start());
        Mocked { rt, server }
    }

    fn answer(&self, response: ResponseTemplate) {
        self.rt.block_on(
            Mock::given(method("POST"))
                .and(path("/v1/chat/completions"))
                .respond_with(response)
                .mount(&self.server),
        );
    }

    fn requests(&self) -> Vec<Request> {
        self.rt
            .block_on(self.server.received_requests())
            .expect("recording is on")
    }

    fn config(&self) -> OpenAiConfig {
        OpenAiConfig {
            base_url: format!("{}/v1", self.server.uri()),
            model: "qwen2.5vl:7b".into(),
            api_key_env: "CAPE_TEST_UNUSED_KEY".into(),
            timeout_s: 5.0,
            max_retries: 2,
            temperature: 0.0,
            max_tokens: 256,
            images: true,
        }
    }
}

/// The backend over the real HTTP client.
fn backend(cfg: &OpenAiConfig, key: Option<&str>) -> OpenAiBackend {
    let chat = HttpChat::with_key(cfg, key.map(str::to_string)).expect("a client");
    OpenAiBackend::new(Arc::new(chat), cfg.images)
}

/// The shipped parking lot.
fn parking_lot() -> Map {
    Map::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fleet_configs/maps/parking_lot.toml"
    ))
    .expect("the shipped map")
}

/// Poses along a polyline, a waypoint at most `step` apart, facing the way of travel.
fn polyline(points: &[(f64, f64)], step: f64) -> Vec<Pose> {
    let mut out = vec![];
    for w in points.windows(2) {
        let ((ax, ay), (bx, by)) = (w[0], w[1]);
        let theta = (by - ay).atan2(bx - ax).to_degrees();
        let n = ((bx - ax).hypot(by - ay) / step).ceil().max(1.0) as usize;
        if out.is_empty() {
            out.push(Pose::new(ax, ay, theta));
        }
        for i in 1..=n {
            let t = i as f64 / n as f64;
            out.push(Pose::new(ax + (bx - ax) * t, ay + (by - ay) * t, theta));
        }
    }
    out
}

fn completion(text: &str) -> ResponseTemplate {
    ResponseTemplate::new(200).set_body_json(serde_json::json!({
        "id": "chatcmpl-1",
        "object": "chat.completion",
        "model": "qwen2.5vl:7b",
        "choices": [{"index": 0, "message": {"role": "assistant", "content": text},
                     "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 900, "completion_tokens": 40, "total_tokens": 940}
    }))
}

struct Fixture {
    world: World,
}

impl Fixture {
    fn new() -> Fixture {
        let map: Map = parking_lot();
        Fixture {
            world: World::new(&map, VehicleParams::default()),
        }
    }

    fn situation(&self) -> Situation<'_> {
        let v = self.world.vehicle();
        let mine = polyline(&[(700.0, 950.0), (1300.0, 950.0)], v.max_step);
        let theirs = polyline(&[(3000.0, 1900.0), (3000.0, 1400.0)], v.max_step);
        let goal = self.world.map().place("8").expect("the exit");
        Situation {
            me: "car_1".into(),
            my_pose: *mine.last().expect("pose"),
            my_history: mine,
            my_goal: Some(Goal {
                pose: goal.pose,
                place: Some("8".into()),
            }),
            peers: vec![PeerTrack {
                id: "car_2".into(),
                pose: *theirs.last().expect("pose"),
                history: theirs,
            }],
            members: vec!["car_1".into(), "car_2".into()],
            round: 0,
            utterances: vec![Spoken {
                speaker: "car_2".into(),
                round: 0,
                text: "Heading up to the far right; I can wait for you.".into(),
            }],
            world: &self.world,
        }
    }

    fn program(&self) -> ProgramContext<'_> {
        let v = self.world.vehicle();
        ProgramContext {
            situation: self.situation(),
            instruction: "Go first; car_2 waits for you.".into(),
            candidates: vec![
                polyline(&[(1300.0, 950.0), (3600.0, 950.0)], v.max_step),
                polyline(
                    &[(1300.0, 950.0), (1300.0, 1900.0), (3600.0, 1900.0)],
                    v.max_step,
                ),
            ],
            predicted: vec![(
                "car_2".into(),
                polyline(&[(3000.0, 1400.0), (3000.0, 600.0)], v.max_step),
            )],
        }
    }
}

fn user_content(req: &Request) -> serde_json::Value {
    let body: serde_json::Value = serde_json::from_slice(&req.body).expect("a JSON body");
    body["messages"][1]["content"].clone()
}

#[test]
fn the_program_request_carries_the_model_the_picture_and_the_candidates() {
    let m = Mocked::start();
    m.answer(completion(
        "Here is the program:\n```python\nselect_path(1, \"car_1\")\nwait(2, 4, \"car_1\")\n```\nIt keeps clear.",
    ));
    let fx = Fixture::new();
    let ctx = fx.program();
    let b = backend(&m.config(), Some("sk-test-key"));
    let program = b.program(&ctx).expect("a program");
    assert_eq!(program, "select_path(1, \"car_1\")\nwait(2, 4, \"car_1\")");

    let reqs = m.requests();
    assert_eq!(reqs.len(), 1);
    let req = &reqs[0];
    assert_eq!(
        req.headers
            .get("authorization")
            .and_then(|v| v.to_str().ok()),
        Some("Bearer sk-test-key")
    );
    let body: serde_json::Value = serde_json::from_slice(&req.body).expect("a JSON body");
    assert_eq!(body["model"], "qwen2.5vl:7b");
    assert_eq!(body["messages"][0]["role"], "system");
    assert_eq!(body["messages"][1]["role"], "user");
    let parts = user_content(req);
    let text = parts[0]["text"].as_str().expect("the text part");
    assert!(text.starts_with("Task: DSL program for car_1."), "{text}");
    // Every candidate's first and last waypoints, with their indices, and the prediction.
    for (i, c) in ctx.candidates.iter().enumerate() {
        let last = c.len() - 1;
        let end = c[last];
        assert!(
            text.contains(&format!("Path {i}: 0: (1300, 950, ")),
            "{text}"
        );
        assert!(
            text.contains(&format!("{last}: ({:.0}, {:.0}, ", end.x, end.y)),
            "path {i}'s last waypoint in {text}"
        );
    }
    assert!(text.contains("car_2: 0: (3000, 1400, "), "{text}");
    assert!(text.contains("Go first; car_2 waits for you."));
    let url = parts[1]["image_url"]["url"]
        .as_str()
        .expect("an image part");
    let b64 = url
        .strip_prefix("data:image/png;base64,")
        .expect("a PNG data URL");
    let png = base64::engine::general_purpose::STANDARD
        .decode(b64)
        .expect("base64");
    let img = Pixmap::decode_png(&png).expect("the PNG decodes");
    assert!(img.width() >= 640 && img.width() <= 1280, "{}", img.width());

    let u = b.usage();
    assert_eq!(
        (u.prompt_tokens, u.completion_tokens, u.requests),
        (900, 40, 1)
    );
}

#[test]
fn the_other_steps_are_asked_and_read() {
    let m = Mocked::start();
    let fx = Fixture::new();
    let b = backend(&m.config(), None);

    m.answer(completion(
        "Utterance: \"Heading to the exit on the right, please let me pass.\"",
    ));
    let said = b
        .utterance(&UtteranceContext {
            situation: fx.situation(),
            my_path: Some(fx.program().candidates[0].clone()),
        })
        .expect("an utterance");
    assert_eq!(
        said,
        "Heading to the exit on the right, please let me pass."
    );

    m.rt.block_on(m.server.reset());
    m.answer(completion("car_2: 5 (0.8)"));
    let goals = b
        .infer_goals(&GoalContext {
            situation: fx.situation(),
        })
        .expect("goals");
    assert_eq!(goals.len(), 1);
    assert_eq!(goals[0].agent, "car_2");
    assert_eq!(
        goals[0].goal.as_ref().and_then(|g| g.place.as_deref()),
        Some("5")
    );
    assert_eq!(goals[0].confidence, 0.8);
    let req = &m.requests()[0];
    assert!(
        req.headers.get("authorization").is_none(),
        "no key, no header"
    );
    let parts = user_content(req);
    assert!(parts[0]["text"]
        .as_str()
        .is_some_and(|t| t.contains("car_2 has been at, oldest first: (3000, 1900, ")));
    assert!(parts[1]["image_url"]["url"]
        .as_str()
        .is_some_and(|u| u.starts_with("data:image/png;base64,")));

    m.rt.block_on(m.server.reset());
    m.answer(completion("**Instruction:** Go first; car_2 waits."));
    let instruction = b
        .instruction(&InstructionContext {
            situation: fx.situation(),
            inferred: goals,
        })
        .expect("an instruction");
    assert_eq!(instruction, "Go first; car_2 waits.");
    assert_eq!(b.usage().requests, 3);
    assert_eq!(b.usage().total(), 3 * 940);
}

#[test]
fn a_text_only_model_gets_no_image() {
    let m = Mocked::start();
    m.answer(completion("select_path(0, \"car_1\")"));
    let fx = Fixture::new();
    let cfg = OpenAiConfig {
        images: false,
        ..m.config()
    };
    let b = backend(&cfg, None);
    b.program(&fx.program()).expect("a program");
    let content = user_content(&m.requests()[0]);
    let text = content.as_str().expect("plain text content");
    assert!(!text.contains("THE IMAGE"), "{text}");
}

#[test]
fn garbage_is_an_unusable_answer() {
    let fx = Fixture::new();
    for (body, what) in [
        (
            ResponseTemplate::new(200).set_body_string("<html>oops</html>"),
            "not a chat completion",
        ),
        (
            ResponseTemplate::new(200).set_body_json(serde_json::json!({"choices": []})),
            "no choices",
        ),
        (completion("I would rather not say."), "no DSL call"),
        (completion("def plan():\n    return 1"), "no DSL call"),
    ] {
        let m = Mocked::start();
        m.answer(body);
        let b = backend(&m.config(), None);
        match b.program(&fx.program()) {
            Err(BackendError::BadResponse { reason, .. }) => {
                assert!(reason.contains(what), "{what}: {reason}")
            }
            other => panic!("{what}: {other:?}"),
        }
        assert_eq!(
            m.requests().len(),
            1,
            "{what}: an unusable 200 is not retried"
        );
    }
}

#[test]
fn http_500_is_retried_then_given_up() {
    let m = Mocked::start();
    m.answer(ResponseTemplate::new(500).set_body_string("model crashed"));
    let fx = Fixture::new();
    let b = backend(&m.config(), None);
    let e = b.program(&fx.program()).expect_err("no answer");
    assert!(
        matches!(&e, BackendError::Unavailable(r) if r.contains("500") && r.contains("model crashed")),
        "{e}"
    );
    assert_eq!(
        m.requests().len(),
        3,
        "the first try and max_retries = 2 more"
    );
    assert_eq!(b.usage().requests, 3);
}

#[test]
fn http_429_is_retried_after_its_retry_after() {
    let m = Mocked::start();
    m.rt.block_on(
        Mock::given(method("POST"))
            .respond_with(ResponseTemplate::new(429).insert_header("retry-after", "1"))
            .up_to_n_times(1)
            .mount(&m.server),
    );
    m.answer(completion("select_path(0, \"car_1\")"));
    let fx = Fixture::new();
    let b = backend(&m.config(), None);
    let started = Instant::now();
    assert_eq!(
        b.program(&fx.program()).expect("answered on the retry"),
        "select_path(0, \"car_1\")"
    );
    assert!(
        started.elapsed() >= Duration::from_secs(1),
        "waited out Retry-After"
    );
    assert_eq!(m.requests().len(), 2);
}

#[test]
fn a_429_asking_for_longer_than_the_deadline_gives_up_at_once() {
    let m = Mocked::start();
    m.answer(ResponseTemplate::new(429).insert_header("retry-after", "60"));
    let fx = Fixture::new();
    let cfg = OpenAiConfig {
        images: false,
        ..m.config()
    };
    let b = backend(&cfg, None);
    let started = Instant::now();
    let e = b.program(&fx.program()).expect_err("no answer");
    assert!(
        matches!(&e, BackendError::Unavailable(r) if r.contains("429")),
        "{e}"
    );
    assert!(
        started.elapsed() < Duration::from_secs(5),
        "did not sleep past the deadline"
    );
    assert_eq!(m.requests().len(), 1);
}

#[test]
fn a_slow_answer_ends_at_the_deadline() {
    let m = Mocked::start();
    m.answer(completion("select_path(0, \"car_1\")").set_delay(Duration::from_secs(10)));
    let fx = Fixture::new();
    // Text only: the deadline is the HTTP budget, and drawing the picture (slow in a debug
    // build on a loaded machine) comes before it.
    let cfg = OpenAiConfig {
        timeout_s: 0.5,
        max_retries: 3,
        images: false,
        ..m.config()
    };
    let b = backend(&cfg, None);
    let started = Instant::now();
    let e = b.program(&fx.program()).expect_err("too slow");
    let took = started.elapsed();
    assert!(matches!(e, BackendError::Timeout { .. }), "{e}");
    assert!(took >= Duration::from_millis(450), "{took:?}");
    assert!(
        took < Duration::from_secs(3),
        "the whole step, retries included, took {took:?}"
    );
}

#[test]
fn no_server_is_unavailable_within_the_deadline() {
    // Bind a port, then free it: nothing listens there.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let cfg = OpenAiConfig {
        base_url: format!("http://127.0.0.1:{port}/v1"),
        model: "m".into(),
        api_key_env: "CAPE_TEST_UNUSED_KEY".into(),
        timeout_s: 2.0,
        max_retries: 1,
        temperature: 0.0,
        max_tokens: 64,
        images: false,
    };
    let fx = Fixture::new();
    let b = backend(&cfg, None);
    let started = Instant::now();
    let e = b.program(&fx.program()).expect_err("nobody there");
    assert!(matches!(e, BackendError::Unavailable(_)), "{e}");
    assert!(started.elapsed() < Duration::from_secs(3));
}

#[test]
fn hostile_answers_are_cut_down_to_calls() {
    let fx = Fixture::new();
    let m = Mocked::start();
    let mut huge = String::from("Sure, here is a long plan.\n");
    for i in 0..5000 {
        huge.push_str(&format!("wait({i}, 1e308, \"car_2\")\nprint('hi')\n"));
    }
    m.answer(completion(&huge));
    let b = backend(&m.config(), None);
    let p = b.program(&fx.program()).expect("calls to verify");
    assert_eq!(
        p.lines().count(),
        cape_negotiation::openai::answer::MAX_PROGRAM_LINES
    );
    assert!(!p.contains("Sure"));
}

#[test]
fn a_goal_the_map_does_not_have_is_unusable() {
    let m = Mocked::start();
    m.answer(completion("car_2: the moon"));
    let fx = Fixture::new();
    let b = backend(&m.config(), None);
    let e = b
        .infer_goals(&GoalContext {
            situation: fx.situation(),
        })
        .expect_err("no such place");
    assert!(matches!(e, BackendError::BadResponse { .. }), "{e}");
}
