//! Arbitrary bytes into the RTDE decoder and framer (checks::rtde_decode).
#![no_main]
#[path = "../checks.rs"]
mod checks;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    checks::rtde_decode(data);
});
