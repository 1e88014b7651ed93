#![no_main]
#[path = "../../checks.rs"]
#[allow(dead_code)]
mod checks;
#[path = "../support.rs"]
#[allow(dead_code)]
mod support;

libfuzzer_sys::fuzz_target!(
    init: support::report_panics_without_aborting(),
    |data: &[u8]| support::enforce(support::dataset_cache(data))
);
