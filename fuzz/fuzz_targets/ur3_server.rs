//! A byte stream into one connection of the virtual UR3, in process, then camera request lines (checks::ur3_server).
#![no_main]
#[path = "../checks.rs"]
mod checks;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    checks::ur3_server(data);
});
