#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| pace_fuzz::bus_decode::run(data));
