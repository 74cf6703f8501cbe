//! Output files: one directory per run, written atomically.
//!
//! A run writes into a temporary sibling directory (`.NAME.partial-PID`) and renames it to its
//! final name only after every file is complete, so a failed or interrupted run leaves no half
//! output. An existing output directory is replaced only with `--force`, only if kairos wrote
//! it, never if it is the current, home or root directory or holds the scenario's files, and
//! atomically ([`safety`]).
//! Every file's bytes depend only on the scenario and the seed: no wall-clock time, host name or
//! thread count is written anywhere (`docs/determinism.md`).

pub mod chart;
pub mod network;
pub mod plot;
pub mod plot_channel;
pub mod plot_compare;
pub mod plot_kinds;
pub mod plot_schedule;
pub mod plot_sweep;
pub mod report;
pub mod safety;

use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use crate::time::SimTime;
use safety::Guard;

/// An output directory being written.
pub struct OutputDir {
    final_path: PathBuf,
    tmp_path: PathBuf,
    force: bool,
    committed: bool,
    files: Vec<String>,
    guard: Guard,
}

/// Why an output directory could not be created or committed.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The directory exists and `--force` was not given; nothing was written.
    #[error(
        "output directory {0} already exists; pass --force to replace it (nothing was written)"
    )]
    Exists(PathBuf),
    /// `--force` may not replace it ([`safety`]); nothing was touched.
    #[error("{0}")]
    Refused(String),
    /// The output directory cannot be created (its parent is not a directory, no permission,
    /// ...); nothing was run.
    #[error("cannot create the output directory {path}: {source} (nothing was written)")]
    Create {
        /// The path.
        path: PathBuf,
        /// The error.
        source: io::Error,
    },
    /// An I/O error; the partial output was removed.
    #[error("cannot write {path}: {source} (the partial output was removed)")]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        source: io::Error,
    },
}

impl OutputError {
    /// True for a directory that exists, may not be replaced or cannot be created (found
    /// before anything runs: bad input, the CLI's exit code 2); false for an I/O error while
    /// writing (exit code 1).
    pub fn is_input(&self) -> bool {
        match self {
            OutputError::Exists(_) | OutputError::Refused(_) | OutputError::Create { .. } => true,
            OutputError::Io { .. } => false,
        }
    }
}

impl From<safety::Refused> for OutputError {
    fn from(r: safety::Refused) -> Self {
        OutputError::Refused(r.0)
    }
}

impl OutputDir {
    /// Prepares to write `path`: removes stale partials of it ([`safety::clean_stale`]), then
    /// fails at once if it exists and `force` is false, if `guard` protects it, or if it is not
    /// a directory kairos wrote ([`safety::check_replaceable`]). An existing `path` that is a
    /// symbolic link stays a link: the directory it points to is what gets replaced.
    pub fn create(path: &Path, force: bool, guard: &Guard) -> Result<OutputDir, OutputError> {
        let final_path = resolve(path)?;
        safety::clean_stale_and_say(&final_path);
        let exists = std::fs::symlink_metadata(&final_path).is_ok();
        if exists {
            if !force {
                return Err(OutputError::Exists(path.to_path_buf()));
            }
            guard.check(&final_path)?;
            safety::check_replaceable(&final_path)?;
        }
        let (parent, _) = safety::split(&final_path);
        let create = |source| OutputError::Create {
            path: path.to_path_buf(),
            source,
        };
        std::fs::create_dir_all(&parent).map_err(create)?;
        let tmp_path = safety::partial_path(&final_path, std::process::id());
        // A partial under this process's own PID is a dead process's (PIDs are reused).
        if std::fs::symlink_metadata(&tmp_path).is_ok() {
            std::fs::remove_dir_all(&tmp_path).map_err(create)?;
        }
        std::fs::create_dir(&tmp_path).map_err(create)?;
        Ok(OutputDir {
            final_path,
            tmp_path,
            force,
            committed: false,
            files: Vec::new(),
            guard: guard.clone(),
        })
    }

    /// Writes a whole file into the directory.
    pub fn write(&mut self, name: &str, bytes: &[u8]) -> Result<(), OutputError> {
        let p = self.tmp_path.join(name);
        if let Some(parent) = p.parent() {
            std::fs::create_dir_all(parent).map_err(|source| OutputError::Io {
                path: p.clone(),
                source,
            })?;
        }
        std::fs::write(&p, bytes).map_err(|source| OutputError::Io { path: p, source })?;
        self.files.push(name.to_string());
        Ok(())
    }

    /// Records a file that was streamed into [`OutputDir::tmp_path`] during the run
    /// ([`FileStream`]).
    pub fn adopt(&mut self, name: &str) {
        self.files.push(name.to_string());
    }

    /// Names of the files written so far, in order.
    pub fn files(&self) -> &[String] {
        &self.files
    }

    /// The directory being written (temporary until commit).
    pub fn tmp_path(&self) -> &Path {
        &self.tmp_path
    }

    /// The name the directory gets at commit (an existing `--out` symlink resolved).
    pub fn final_path(&self) -> &Path {
        &self.final_path
    }

    /// Puts the directory under its final name ([`safety::replace`]: the old one, if any, is
    /// checked again, renamed aside, the new one renamed in, the old one deleted).
    pub fn commit(mut self) -> Result<PathBuf, OutputError> {
        if std::fs::symlink_metadata(&self.final_path).is_ok() {
            if !self.force {
                return Err(OutputError::Exists(self.final_path.clone()));
            }
            // It may have changed while the run went on.
            self.guard.check(&self.final_path)?;
            safety::check_replaceable(&self.final_path)?;
        }
        let old = safety::old_path(&self.final_path, std::process::id());
        let warnings = safety::replace(&mut safety::RealFs, &self.tmp_path, &self.final_path, &old)
            .map_err(|source| OutputError::Io {
                path: self.final_path.clone(),
                source,
            })?;
        for w in warnings {
            eprintln!("{w}");
        }
        self.committed = true;
        Ok(self.final_path.clone())
    }
}

/// The path an output goes to: `path` itself, or, if it exists, its canonical form (a symbolic
/// link resolved to the directory it points to). A dangling link is refused.
pub fn resolve(path: &Path) -> Result<PathBuf, OutputError> {
    match std::fs::symlink_metadata(path) {
        Err(_) => Ok(path.to_path_buf()),
        Ok(_) => std::fs::canonicalize(path).map_err(|e| {
            OutputError::Refused(format!(
                "{} is a symbolic link that cannot be followed ({e}); nothing was written",
                path.display()
            ))
        }),
    }
}

impl Drop for OutputDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.tmp_path);
        }
    }
}

/// Formats an instant as seconds with nine decimals, exactly (from integer nanoseconds).
pub fn fmt_time_s(t: SimTime) -> String {
    let mut s = String::with_capacity(20);
    push_time_s(&mut s, t);
    s
}

/// Appends [`fmt_time_s`]`(t)` to `buf` without allocating.
pub fn push_time_s(buf: &mut String, t: SimTime) {
    let ns = t.as_nanos();
    let mut digits = itoa::Buffer::new();
    buf.push_str(digits.format(ns / 1_000_000_000));
    buf.push('.');
    let frac = digits.format(ns % 1_000_000_000);
    for _ in frac.len()..9 {
        buf.push('0');
    }
    buf.push_str(frac);
}

/// Formats a float for CSV: the shortest decimal that round-trips (Żmij, the algorithm
/// `serde_json` uses: deterministic, with an exponent when that is shorter, e.g. `3.5e-20`,
/// `1.0`, `1.2345678901234568e17`); zero (also -0) is written `0`.
pub fn fmt_f64(x: f64) -> String {
    let mut s = String::with_capacity(24);
    push_f64(&mut s, x);
    s
}

/// Appends [`fmt_f64`]`(x)` to `buf` without allocating.
pub fn push_f64(buf: &mut String, x: f64) {
    if x == 0.0 {
        buf.push('0'); // also maps -0 to 0
        return;
    }
    let mut b = zmij::Buffer::new();
    let s = b.format(x);
    // Żmij writes a positive exponent as `e+17`; the CSV format has always written `e17`
    // (values of magnitude 1e16 and above only).
    if x.abs() >= 1e16
        && let Some(i) = s.bytes().position(|c| c == b'+')
    {
        buf.push_str(&s[..i]);
        buf.push_str(&s[i + 1..]);
    } else {
        buf.push_str(s);
    }
}

/// Size of the chunks a [`FileStream`] is fed with (fits the L2 cache: the bytes are hashed
/// and copied to the page cache while still hot).
pub const STREAM_CHUNK: usize = 128 * 1024;

/// A file written into an output directory while the run is going, in chunks, each hashed
/// (SHA-256, for `manifest.json`) on the way. Large files (`trace.csv`, `frames.pcap`) go this
/// way under `kairos run` so that they never sit whole in memory: the file buffers' page faults
/// were 14 % of the `pbasc_delay` run (`docs/performance.md`). The first I/O error is kept and
/// reported by [`FileStream::finish`]; later chunks are dropped. A failed run's directory is
/// removed whole by [`OutputDir`], so a half-written stream is never seen.
pub struct FileStream {
    file: std::fs::File,
    hasher: sha2::Sha256,
    path: PathBuf,
    error: Option<io::Error>,
}

impl std::fmt::Debug for FileStream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FileStream")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl FileStream {
    /// Creates (truncates) the file.
    pub fn create(path: &Path) -> Result<FileStream, OutputError> {
        use sha2::Digest;
        let file = std::fs::File::create(path).map_err(|source| OutputError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(FileStream {
            file,
            hasher: sha2::Sha256::new(),
            path: path.to_path_buf(),
            error: None,
        })
    }

    /// Appends `bytes` to the file and to the hash.
    pub fn write(&mut self, bytes: &[u8]) {
        use sha2::Digest;
        if self.error.is_some() {
            return;
        }
        self.hasher.update(bytes);
        if let Err(e) = self.file.write_all(bytes) {
            self.error = Some(e);
        }
    }

    /// Closes the file; the lower-case hex SHA-256 of everything written, as [`sha256_hex`].
    pub fn finish(self) -> Result<String, OutputError> {
        use sha2::Digest;
        if let Some(source) = self.error {
            return Err(OutputError::Io {
                path: self.path,
                source,
            });
        }
        Ok(hex(&self.hasher.finalize()))
    }
}

/// A CSV trace: a header of named columns, `t` (seconds) first, then rows of numbers.
#[derive(Debug, Default)]
pub struct Trace {
    columns: Vec<String>,
    buf: String,
    rows: usize,
    /// `false`: rows are counted but not formatted (runs whose files nobody writes).
    discard: bool,
    /// Where full chunks of `buf` go, if the trace is streamed ([`Trace::stream_to`]).
    stream: Option<FileStream>,
}

impl Trace {
    /// A trace with the given signal columns (a `t` column, in seconds, is prepended).
    pub fn new(columns: Vec<String>) -> Trace {
        let mut buf = String::from("t");
        for c in &columns {
            buf.push(',');
            buf.push_str(c);
        }
        buf.push('\n');
        Trace {
            columns,
            buf,
            rows: 0,
            discard: false,
            stream: None,
        }
    }
    /// Streams the trace into the file at `path` (created now) instead of keeping it in memory:
    /// every [`STREAM_CHUNK`] bytes of rows are written out; [`Trace::finish_stream`] writes the
    /// rest. The file's bytes are those [`Trace::into_bytes`] would have returned.
    pub fn stream_to(&mut self, path: &Path) -> Result<(), OutputError> {
        self.stream = Some(FileStream::create(path)?);
        self.buf
            .reserve(STREAM_CHUNK + 64 * (self.columns.len() + 1));
        Ok(())
    }
    /// Whether the trace is streamed to a file.
    pub fn is_streamed(&self) -> bool {
        self.stream.is_some()
    }
    /// Writes what is left of a streamed trace and closes the file: its SHA-256 (hex);
    /// `None` if the trace is not streamed.
    pub fn finish_stream(&mut self) -> Option<Result<String, OutputError>> {
        let mut st = self.stream.take()?;
        st.write(self.buf.as_bytes());
        self.buf.clear();
        Some(st.finish())
    }
    /// Stops (`false`) or resumes (`true`) formatting rows: a run that writes no files (a sweep
    /// replication) keeps counting rows without paying for the text.
    pub fn set_recording(&mut self, on: bool) {
        self.discard = !on;
    }
    /// Whether rows are formatted (see [`Trace::set_recording`]).
    pub fn is_recording(&self) -> bool {
        !self.discard
    }
    /// Counts a row without its values (a trace that is not recording: the caller need not
    /// compute them).
    pub fn skip_row(&mut self) {
        self.rows += 1;
    }
    /// Reserves room for `rows` more rows (an estimate; the buffer still grows if needed).
    pub fn reserve_rows(&mut self, rows: usize) {
        if !self.discard && self.stream.is_none() {
            // `t` plus typically 18-22 characters per column.
            self.buf
                .reserve(rows.saturating_mul(12 + 22 * self.columns.len()));
        }
    }
    /// The CSV text as bytes, without copying (of a streamed trace: what is not yet written).
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf.into_bytes()
    }
    /// Column names (without `t`).
    pub fn columns(&self) -> &[String] {
        &self.columns
    }
    /// Appends a row; `values` must have one entry per column.
    pub fn push(&mut self, t: SimTime, values: &[f64]) {
        debug_assert_eq!(values.len(), self.columns.len());
        self.rows += 1;
        if self.discard {
            return;
        }
        push_time_s(&mut self.buf, t);
        for &v in values {
            self.buf.push(',');
            push_f64(&mut self.buf, v);
        }
        self.buf.push('\n');
        if self.buf.len() >= STREAM_CHUNK
            && let Some(st) = self.stream.as_mut()
        {
            st.write(self.buf.as_bytes());
            self.buf.clear();
        }
    }
    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }
    /// The CSV text (of a streamed trace: what is not yet written).
    pub fn as_str(&self) -> &str {
        &self.buf
    }
}

/// Pretty JSON with sorted keys and a trailing newline.
pub fn json_bytes(v: &serde_json::Value) -> Vec<u8> {
    let mut s = serde_json::to_string_pretty(v).expect("JSON values serialise");
    s.push('\n');
    s.into_bytes()
}

/// [`json_bytes`] of a typed record: converted to a JSON value first, so that its keys come out
/// sorted as in every file kairos writes, whatever the order its fields are declared in.
pub fn record_bytes(v: &impl serde::Serialize) -> Vec<u8> {
    json_bytes(&serde_json::to_value(v).unwrap_or(serde_json::Value::Null))
}

/// Lower-case hex SHA-256 of bytes.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::{Digest, Sha256};
    hex(&Sha256::digest(bytes))
}

fn hex(d: &[u8]) -> String {
    let mut s = String::with_capacity(2 * d.len());
    for b in d {
        let _ = write!(s, "{b:02x}");
    }
    s
}

/// Writes to a `Vec<u8>` through `io::Write`.
pub fn to_bytes(f: impl FnOnce(&mut dyn Write) -> io::Result<()>) -> io::Result<Vec<u8>> {
    let mut v = Vec::new();
    f(&mut v)?;
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_are_shortest_round_trip_without_a_plus_sign() {
        // Shortest decimals that round-trip (Steele & White / Ryū / Żmij all agree on digits).
        let cases = [
            (0.1, "0.1"),
            (1.0, "1.0"),
            (-0.0, "0"),
            (0.0, "0"),
            (1e-7, "1e-7"),
            (3.5e-20, "3.5e-20"),
            (0.17003292415659918, "0.17003292415659918"),
            (1e16, "1e16"),
            (1.2345678901234568e17, "1.2345678901234568e17"),
            (-1.7976931348623157e308, "-1.7976931348623157e308"),
            (5e-324, "5e-324"),
            (1e15, "1000000000000000.0"),
        ];
        for (x, want) in cases {
            assert_eq!(fmt_f64(x), want, "{x:e}");
        }
        // Round trip over a spread of magnitudes and signs.
        let mut u: u64 = 0x9E37_79B9_7F4A_7C15;
        for i in 0..20_000 {
            u ^= u << 13;
            u ^= u >> 7;
            u ^= u << 17;
            let x = f64::from_bits(u);
            if !x.is_finite() {
                continue;
            }
            let s = fmt_f64(x);
            assert!(!s.contains('+'), "{s}");
            let back: f64 = s.parse().unwrap();
            assert!(back == x || (x == 0.0 && back == 0.0), "{i}: {x:e} -> {s}");
        }
    }
}
