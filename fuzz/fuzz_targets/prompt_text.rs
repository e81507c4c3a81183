//! Any text as a typed prompt against a scene (checks::prompt_text).
#![no_main]
#[path = "../checks.rs"]
mod checks;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    checks::prompt_text(data);
});
