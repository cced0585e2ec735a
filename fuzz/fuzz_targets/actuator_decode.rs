#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| pace_fuzz::actuator_decode::run(data));
