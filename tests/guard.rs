//! Running the real binary the way a hostile input would meet it: under a memory limit and a
//! wall-clock limit, so that a regression shows up as a failed test, not as a machine that swaps
//! or a suite that hangs.

use std::path::Path;
use std::time::Duration;

use assert_cmd::Command;

/// Address-space limit for a guarded run (1 GiB: a check or a refused run needs a few MB; the
/// binary's own mappings and the thread stacks fit many times over).
pub const MEMORY_LIMIT_KIB: u64 = 1024 * 1024;

/// Wall-clock limit for a guarded run: "within a few seconds".
pub const TIME_LIMIT: Duration = Duration::from_secs(20);

/// The `kairos` binary started through `sh -c 'ulimit -v ...; exec kairos "$@"'`, with a
/// timeout: a run that tries to allocate past [`MEMORY_LIMIT_KIB`] aborts (and the test sees a
/// signal, not exit 2), and one that runs past [`TIME_LIMIT`] is killed.
pub fn kairos_bounded(cwd: &Path) -> Command {
    let bin = assert_cmd::cargo::cargo_bin("kairos");
    let mut c = Command::new("sh");
    c.arg("-c")
        .arg(format!(
            "ulimit -v {MEMORY_LIMIT_KIB} || exit 97; exec \"$0\" \"$@\""
        ))
        .arg(bin)
        .current_dir(cwd)
        .timeout(TIME_LIMIT);
    c
}

/// Runs `kairos ARGS` bounded in `cwd` and asserts exit code 2 with every `needle` in stderr;
/// returns stderr.
pub fn expect_input_error(cwd: &Path, args: &[&str], needles: &[&str]) -> String {
    let out = kairos_bounded(cwd).args(args).output().expect("spawn sh");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(
        out.status.code(),
        Some(2),
        "kairos {args:?}: expected exit 2, got {:?}\nstderr:\n{stderr}",
        out.status
    );
    for n in needles {
        assert!(
            stderr.contains(n),
            "kairos {args:?}: stderr lacks {n:?}:\n{stderr}"
        );
    }
    stderr
}
