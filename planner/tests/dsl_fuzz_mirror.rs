//! The `dsl_verify` fuzz target's invariants in the normal test suite: the same check
//! (`fuzz/src/dsl.rs`, included, not copied) on every program of the committed fuzz corpus,
//! on mutations of it and on generated programs for the target's parking-lot scene.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

#[path = "../../fuzz/src/dsl.rs"]
mod fuzz_dsl;

use std::path::PathBuf;
use std::sync::OnceLock;

use fuzz_dsl::{check, scene};
use proptest::prelude::*;

/// The committed corpus of the `dsl_verify` target, in file-name order (read once).
fn corpus() -> &'static [Vec<u8>] {
    static CORPUS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    CORPUS.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus/dsl_verify");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        files.iter().map(|f| std::fs::read(f).unwrap()).collect()
    })
}

/// The fuzz target's input conversion.
fn run(bytes: &[u8]) {
    check(&String::from_utf8_lossy(bytes));
}

#[test]
fn the_scene_is_safe_and_conflicted() {
    let s = scene();
    assert_eq!(s.candidates.len(), 4);
    // Candidate 0 drives head-on into car_2: the verifier has a conflict to keep or ease.
    assert!(s.base[0]
        .unresolved_conflicts
        .iter()
        .any(|c| c.peer == "car_2"));
}

#[test]
fn corpus_holds() {
    let corpus = corpus();
    assert!(corpus.len() >= 10, "the committed corpus is missing");
    for bytes in corpus {
        run(bytes);
    }
}

#[test]
fn seeds_from_the_docs_hold() {
    let v = check(
        "```python\nselect_path(0, \"car_1\")\nwait(0, 3, \"car_1\")  # let car_2 pass\n\
         modify_translation(4, 0, -100, car_1)\ninsert_waypoint(6, 2200, 800, 'car_1');\n\
         teleport(3, \"car_1\")\nwait(1, 1, \"car_2\")\n```",
    );
    assert_eq!(v.lines.len(), 6);
}

/// A line as a model might write it for this scene, or something worse.
fn line() -> impl Strategy<Value = String> {
    let agent = prop_oneof![
        8 => Just("\"car_1\"".to_string()),
        1 => Just("car_1".to_string()),
        1 => Just("'car_2'".to_string()),
        1 => "\"[a-z_0-9 #()]{0,8}\"",
    ];
    let num = prop_oneof![
        4 => (-300i64..=300).prop_map(|v| v.to_string()),
        1 => proptest::num::f64::ANY.prop_map(|v| format!("{v:e}")),
        1 => prop_oneof![
            Just("nan".to_string()),
            Just("1e999".to_string()),
            Just("-0".to_string()),
            Just("1e6".to_string()),
            Just("0.5".to_string()),
        ],
    ];
    prop_oneof![
        2 => ((0usize..6), agent.clone()).prop_map(|(i, a)| format!("select_path({i}, {a})")),
        4 => ((0usize..24), num.clone(), num.clone(), agent.clone())
            .prop_map(|(s, x, y, a)| format!("modify_translation({s}, {x}, {y}, {a})")),
        2 => ((0usize..24), num.clone(), agent.clone())
            .prop_map(|(s, t, a)| format!("modify_rotation({s}, {t}, {a})")),
        3 => ((0usize..24), 0usize..12, agent.clone())
            .prop_map(|(s, t, a)| format!("wait(step={s}, t={t}, agent={a})")),
        3 => ((0usize..24), 1000i64..3700, 600i64..1300, proptest::option::of(-180i64..180), agent)
            .prop_map(|(s, x, y, t, a)| match t {
                Some(t) => format!("insert_waypoint({s}, {x}, {y}, {t}, {a})"),
                None => format!("insert_waypoint({s}, {x}, {y}, {a})"),
            }),
        1 => ".{0,40}",
        1 => prop_oneof![
            Just("```python".to_string()),
            Just("# yield".to_string()),
            Just(String::new()),
            Just("wait(1, (2), \"car_1\")".to_string()),
            Just("wait(0, 100, \"car_1\")".to_string()),
        ],
    ]
}

/// 64 cases unless `PROPTEST_CASES` asks for more (three verifications per case).
fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(64)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases()))]

    #[test]
    fn generated_programs_hold(lines in proptest::collection::vec(line(), 0..16)) {
        check(&lines.join("\n"));
    }

    #[test]
    fn mutated_corpus_holds(
        pick in any::<prop::sample::Index>(),
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..6),
        extra in line(),
        at in any::<prop::sample::Index>(),
    ) {
        let corpus = corpus();
        let mut bytes = pick.get(corpus).clone();
        for (i, b) in edits {
            if !bytes.is_empty() {
                let i = i.index(bytes.len());
                bytes[i] = b;
            }
        }
        let at = at.index(bytes.len() + 1);
        let mut spliced = bytes[..at].to_vec();
        spliced.push(b'\n');
        spliced.extend_from_slice(extra.as_bytes());
        spliced.push(b'\n');
        spliced.extend_from_slice(&bytes[at..]);
        run(&bytes);
        run(&spliced);
    }
}
