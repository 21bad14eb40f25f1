//! Fuzz target: bytes through `cape_protocol::decode` for every message type, with the
//! round-trip and sender-check invariants of `cape_fuzz::wire::check`.

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    cape_fuzz::wire::check(data);
});
