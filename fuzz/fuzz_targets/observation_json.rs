//! An observation line from the camera port, answered by a tiny policy (checks::observation_json).
#![no_main]
#[path = "../checks.rs"]
mod checks;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    checks::observation_json(data);
});
