//! The `wire_decode` fuzz target's invariants in the normal test suite: the same check
//! (`fuzz/src/wire.rs`, included, not copied) on every input of the committed fuzz corpus,
//! on mutations of it and on generated messages.

#![allow(clippy::unwrap_used)] // test helpers outside #[test] fns

#[path = "../../fuzz/src/wire.rs"]
mod fuzz_wire;

use std::path::PathBuf;
use std::sync::OnceLock;

use cape_protocol::{encode, AgentId, Command, Motion, Pose, SessionMsg, SessionOpen};
use fuzz_wire::{check, split};
use proptest::prelude::*;

/// The committed corpus of the `wire_decode` target, in file-name order (read once).
fn corpus() -> &'static [Vec<u8>] {
    static CORPUS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    CORPUS.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../fuzz/corpus/wire_decode");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        files.iter().map(|f| std::fs::read(f).unwrap()).collect()
    })
}

/// `payload`, arriving on the key of `key`.
fn on_key(payload: &[u8], key: &str) -> Vec<u8> {
    let mut v = payload.to_vec();
    v.push(0);
    v.extend_from_slice(key.as_bytes());
    v
}

#[test]
fn corpus_holds() {
    let corpus = corpus();
    assert!(corpus.len() >= 10, "the committed corpus is missing");
    let decoded: usize = corpus.iter().map(|c| check(c)).sum();
    assert!(decoded > 0, "no corpus input decodes as any message");
}

#[test]
fn the_key_id_follows_the_last_nul() {
    assert_eq!(split(b"{}"), (&b"{}"[..], None));
    assert_eq!(split(b"{}\0car_1"), (&b"{}"[..], Some("car_1".to_string())));
    assert_eq!(split(b"a\0b\0"), (&b"a\0b"[..], Some(String::new())));
    // A golden pose decodes as a pose (and, being a pose, as nothing else), on its key and
    // off it alike: the check compares the two.
    let pose =
        std::fs::read(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/pose.json"))
            .unwrap();
    assert_eq!(check(&pose), 1);
    assert_eq!(check(&on_key(&pose, "car_1")), 1);
    assert_eq!(check(&on_key(&pose, "car_2")), 1);
}

fn id() -> impl Strategy<Value = AgentId> {
    "[a-z_][a-z0-9_.-]{0,10}".prop_map(|s| AgentId::new(s).unwrap())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn arbitrary_bytes_hold(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        check(&bytes);
    }

    #[test]
    fn mutated_corpus_holds(
        pick in any::<prop::sample::Index>(),
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..6),
        cut in any::<prop::sample::Index>(),
    ) {
        let corpus = corpus();
        let mut bytes = pick.get(corpus).clone();
        for (i, b) in edits {
            if !bytes.is_empty() {
                let i = i.index(bytes.len());
                bytes[i] = b;
            }
        }
        bytes.truncate(cut.index(bytes.len() + 1));
        check(&bytes);
    }

    #[test]
    fn generated_messages_hold(
        sender in id(),
        peer in id(),
        seq in any::<u64>(),
        x in proptest::num::f64::NORMAL,
        y in -1e9f64..1e9,
        theta in -180f64..180.0,
        reason in proptest::option::of(".{0,40}"),
        key in proptest::option::of(".{0,20}"),
    ) {
        prop_assume!(peer != sender, "a session has two members");
        let pose = encode(&Pose::new(sender.clone(), seq, x, y, theta));
        let hold = encode(&Command {
            v: 1,
            id: sender.clone(),
            seq,
            step: seq / 2,
            motion: Motion::Hold { reason },
        });
        let open = encode(&SessionMsg::Open(SessionOpen::new(
            sender.clone(), seq, 0, [peer], Some(seq), None, 2000,
        )));
        for m in [pose, hold, open] {
            prop_assert!(check(&m) >= 1, "{}", String::from_utf8_lossy(&m));
            check(&on_key(&m, sender.as_str()));
            if let Some(k) = &key {
                check(&on_key(&m, k));
            }
        }
    }
}
