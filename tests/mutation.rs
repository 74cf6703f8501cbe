//! Mutation property test of parse + validate: byte flips, truncations, deleted keys and
//! swapped value types applied to every bundled scenario (`scenarios/*.toml`), fed in-process
//! through `kairos::scenario::load_str` (what `load` does after reading the file) and
//! `kairos::experiment::prepare`.
//!
//! Property: never a panic, and every error is located (line and column) or at least names a
//! key, unless it is an I/O error (a URDF that cannot be read).
//! The mutations are drawn from a fixed seed, so a failure reproduces; what this test found is
//! kept in `tests/bad_scenarios/` with its expectation line.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

/// Mutations per bundled scenario (well under 1 ms each in release: about 10 s in all).
const PER_SCENARIO: usize = 3000;

/// Values that a swapped-type mutation writes in place of a value.
const VALUES: &[&str] = &[
    "\"text\"",
    "\"\"",
    "1",
    "0",
    "-1",
    "1.5",
    "-0.0",
    "1e300",
    "nan",
    "inf",
    "-inf",
    "true",
    "[]",
    "{}",
    "[1, 2]",
    "[[1.0, 2.0], [3.0]]",
    "\"0 s\"",
    "\"-1 s\"",
    "\"1\"",
    "\"99999999999 h\"",
    "\"5.5 Mbit/s\"",
    "\"12 Mbit/s\"",
    "18446744073709551615",
    "9223372036854775807",
    "{ kind = \"constant\" }",
    "{ fraction_of_rho0 = 2.0 }",
];

/// Bytes a flip writes (TOML punctuation, digits, letters, a multi-byte char).
const BYTES: &[&str] = &[
    "\"", "=", "[", "]", "{", "}", ",", ".", "-", "#", "\n", " ", "0", "9", "x", "e", "_", "'",
    "\\", "µ",
];

fn mutate(text: &str, rng: &mut ChaCha8Rng) -> String {
    let lines: Vec<&str> = text.lines().collect();
    let value_lines: Vec<usize> = (0..lines.len())
        .filter(|&i| {
            let t = lines[i].trim_start();
            !t.starts_with('#') && t.contains('=')
        })
        .collect();
    let boundary = |rng: &mut ChaCha8Rng| {
        let mut i = rng.random_range(0..=text.len());
        while !text.is_char_boundary(i) {
            i -= 1;
        }
        i
    };
    match rng.random_range(0..5) {
        // Byte flip (or insertion).
        0 | 1 => {
            let i = boundary(rng);
            let b = BYTES[rng.random_range(0..BYTES.len())];
            let mut out = text.to_string();
            let j = if rng.random_bool(0.5) {
                (i + 1..=text.len())
                    .find(|&j| text.is_char_boundary(j))
                    .unwrap_or(i)
            } else {
                i
            };
            out.replace_range(i..j, b);
            out
        }
        // Truncation.
        2 => text[..boundary(rng)].to_string(),
        // Deleted key.
        3 if !value_lines.is_empty() => {
            let d = value_lines[rng.random_range(0..value_lines.len())];
            let mut out: Vec<&str> = lines.clone();
            out.remove(d);
            out.join("\n")
        }
        // Swapped type.
        _ if !value_lines.is_empty() => {
            let d = value_lines[rng.random_range(0..value_lines.len())];
            let (key, _) = lines[d].split_once('=').expect("a value line");
            let v = VALUES[rng.random_range(0..VALUES.len())];
            let mut out: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
            out[d] = format!("{key}= {v}");
            out.join("\n")
        }
        _ => text.to_string(),
    }
}

/// Loads (as if from `path`) and checks `text`; `Err(description)` if it panicked or gave an
/// unlocated error.
fn probe(path: &Path, text: &str) -> Result<(), String> {
    let r = std::panic::catch_unwind(|| {
        kairos::scenario::load_str(path, text.to_string(), &[])
            .and_then(|l| kairos::experiment::prepare(&l).map(|_| ()))
    });
    match r {
        Err(p) => Err(format!(
            "panicked: {}",
            p.downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default()
        )),
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => {
            if e.location.is_some() || e.key.is_some() {
                Ok(())
            } else {
                Err(format!("unlocated error without a key: {e}"))
            }
        }
    }
}

fn bundled() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir("scenarios")
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn mutated_bundled_scenarios_never_panic_and_every_error_is_located() {
    // Mutants are checked in memory as if they were the bundled file (URDF paths resolve
    // against `scenarios/`); nothing is written.
    let prev_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let mut failures = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(0x6b61_6972_6f73);
    let mut checked = 0usize;
    for src in bundled() {
        let text = std::fs::read_to_string(&src).unwrap();
        // The unmutated file must pass (the mutations start from a valid scenario).
        assert_eq!(probe(&src, &text), Ok(()), "{}", src.display());
        for k in 0..PER_SCENARIO {
            let m = mutate(&text, &mut rng);
            checked += 1;
            if let Err(why) = probe(&src, &m) {
                failures.push(format!(
                    "{} mutation {k}: {why}\n---\n{m}\n---",
                    src.display()
                ));
            }
        }
    }
    std::panic::set_hook(prev_hook);
    assert!(checked >= 10 * PER_SCENARIO, "only {checked} mutants");
    assert!(
        failures.is_empty(),
        "{} of {checked} mutants failed; first:\n{}",
        failures.len(),
        failures[0]
    );
}

#[test]
fn mutations_change_the_text_and_stay_reproducible() {
    let text = std::fs::read_to_string("scenarios/pbasc_nominal.toml").unwrap();
    let a: Vec<String> = {
        let mut r = ChaCha8Rng::seed_from_u64(7);
        (0..50).map(|_| mutate(&text, &mut r)).collect()
    };
    let b: Vec<String> = {
        let mut r = ChaCha8Rng::seed_from_u64(7);
        (0..50).map(|_| mutate(&text, &mut r)).collect()
    };
    assert_eq!(a, b);
    assert!(a.iter().filter(|m| **m != text).count() >= 45);
}
