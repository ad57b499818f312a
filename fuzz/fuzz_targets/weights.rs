#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| memocc_io::fuzzing::run("weights", data));
