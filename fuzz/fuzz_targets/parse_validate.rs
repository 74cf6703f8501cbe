//! Parse + validate any bytes as a scenario: never a panic, and every error is located or
//! names a key. The input is taken as if it were `scenarios/fuzz.toml`, so URDF paths such as
//! `robots/pbasc_arm.urdf` resolve; seed the corpus with `scenarios/*.toml`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/fuzz.toml"));
    let r = kairos::scenario::load_str(path, text.to_string(), &[])
        .and_then(|l| kairos::experiment::prepare(&l).map(|_| ()));
    if let Err(e) = r {
        assert!(
            e.location.is_some() || e.key.is_some(),
            "unlocated error without a key: {e}"
        );
    }
});
