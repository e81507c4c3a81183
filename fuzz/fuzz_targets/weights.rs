//! Arbitrary bytes as a weight file, as they come and with a valid checksum (checks::weight_file).
#![no_main]
#[path = "../checks.rs"]
mod checks;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    checks::weight_file(data);
});
