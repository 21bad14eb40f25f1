//! Fuzz target: text through the DSL parser, the editor and the verifier on the parking-lot
//! scene of `cape_fuzz::dsl`, with the invariants of `cape_fuzz::dsl::check`.

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    cape_fuzz::dsl::check(&String::from_utf8_lossy(data));
});
