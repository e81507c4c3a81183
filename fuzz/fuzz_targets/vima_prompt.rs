//! A VIMA-style multimodal prompt, as JSON and as a template (checks::vima_prompt).
#![no_main]
#[path = "../checks.rs"]
mod checks;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    checks::vima_prompt(data);
});
