//! Reading an FMU archive: a zip with `modelDescription.xml` at its root, the binaries under
//! `binaries/<platform>/` and optional `resources/`. Hostile archives are refused, never
//! trusted: the archive file, the number of entries, `modelDescription.xml` and the bytes
//! extracted are capped ([`super::MAX_FMU_BYTES`] and the others, `docs/limits.md`) by
//! counting the bytes actually inflated, not the sizes the archive claims; an entry whose path
//! is absolute or leaves the directory (`..`) is an error; only the binary of this platform
//! and `resources/` are extracted, into a fresh temporary directory that is removed when the
//! [`Extracted`] is dropped.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use super::{MAX_EXTRACTED_BYTES, MAX_FMU_BYTES, MAX_MODEL_DESCRIPTION_BYTES, MAX_ZIP_ENTRIES};

/// An FMU opened: its `modelDescription.xml` and the names of its entries.
pub struct Archive {
    zip: zip::ZipArchive<std::io::Cursor<Vec<u8>>>,
    /// The text of `modelDescription.xml`.
    pub model_description: String,
}

/// The extracted part of an FMU, in a temporary directory removed on drop.
pub struct Extracted {
    dir: tempfile::TempDir,
    /// The shared library of this platform.
    pub binary: PathBuf,
}

impl Extracted {
    /// The `resources` directory (created empty if the FMU has none).
    pub fn resources(&self) -> PathBuf {
        self.dir.path().join("resources")
    }
}

impl std::fmt::Debug for Extracted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Extracted")
            .field("binary", &self.binary)
            .finish()
    }
}

/// The FMI platform folder of this machine (`binaries/<folder>/`), per FMI version.
pub fn platform_folder(v: super::FmiVersion) -> Option<&'static str> {
    let v2 = v == super::FmiVersion::V2;
    if cfg!(all(target_os = "linux", target_arch = "x86_64")) {
        Some(if v2 { "linux64" } else { "x86_64-linux" })
    } else if cfg!(all(target_os = "linux", target_arch = "x86")) {
        Some(if v2 { "linux32" } else { "x86-linux" })
    } else if cfg!(all(target_os = "linux", target_arch = "aarch64")) {
        Some(if v2 { "linux64" } else { "aarch64-linux" })
    } else if cfg!(all(target_os = "macos", target_arch = "x86_64")) {
        Some(if v2 { "darwin64" } else { "x86_64-darwin" })
    } else if cfg!(all(target_os = "macos", target_arch = "aarch64")) {
        Some(if v2 { "darwin64" } else { "aarch64-darwin" })
    } else if cfg!(all(target_os = "windows", target_arch = "x86_64")) {
        Some(if v2 { "win64" } else { "x86_64-windows" })
    } else {
        None
    }
}

/// The file name of a shared library for `model_identifier` on this platform.
pub fn library_name(model_identifier: &str) -> String {
    format!(
        "{model_identifier}{}",
        if cfg!(target_os = "windows") {
            ".dll"
        } else if cfg!(target_os = "macos") {
            ".dylib"
        } else {
            ".so"
        }
    )
}

/// Why an FMU archive cannot be opened or extracted ([`Archive::open`], [`Archive::extract`]).
#[derive(Debug, thiserror::Error)]
pub enum ArchiveError {
    /// The file cannot be opened.
    #[error(
        "FMU file {} cannot be opened: {source} (paths are relative to the scenario file)",
        .path.display()
    )]
    Open {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The path names a directory, device, FIFO or socket.
    #[error(
        "FMU file {} is not a regular file (a directory, device, FIFO or socket); an FMU must be a regular file",
        .0.display()
    )]
    NotRegular(PathBuf),
    /// Reading the file or an entry failed; `what` names it.
    #[error("{what} cannot be read from the archive: {source}")]
    Read {
        /// What was read (`FMU <path>`, `modelDescription.xml`, ...).
        what: String,
        /// Why.
        source: std::io::Error,
    },
    /// The file or an entry is larger than its limit; `what` names it.
    #[error("{what} is larger than {cap} bytes (the limit)")]
    TooLarge {
        /// What was read.
        what: String,
        /// The limit (bytes).
        cap: u64,
    },
    /// The file is not a zip archive.
    #[error("FMU {} is not a zip archive: {source}", .path.display())]
    NotZip {
        /// The file.
        path: PathBuf,
        /// Why.
        source: zip::result::ZipError,
    },
    /// More than [`MAX_ZIP_ENTRIES`] entries.
    #[error("FMU {} has {entries} entries; at most {MAX_ZIP_ENTRIES}", .path.display())]
    TooManyEntries {
        /// The file.
        path: PathBuf,
        /// Its number of entries.
        entries: usize,
    },
    /// An entry's header cannot be read while the archive is opened.
    #[error("FMU {}: entry {index} is unreadable: {source}", .path.display())]
    Entry {
        /// The file.
        path: PathBuf,
        /// The entry's index.
        index: usize,
        /// Why.
        source: zip::result::ZipError,
    },
    /// An entry whose name is absolute or leaves the archive.
    #[error(
        "FMU {}: entry `{name}` is an absolute path or leaves the archive (`..`)",
        .path.display()
    )]
    Escapes {
        /// The file.
        path: PathBuf,
        /// The entry's name.
        name: String,
    },
    /// No `modelDescription.xml` at the root.
    #[error("FMU {} has no modelDescription.xml at its root", .0.display())]
    NoModelDescription(PathBuf),
    /// `modelDescription.xml` is not UTF-8.
    #[error("modelDescription.xml is not UTF-8")]
    NotUtf8,
    /// The temporary directory cannot be created.
    #[error("cannot create a temporary directory for the FMU: {0}")]
    TempDir(std::io::Error),
    /// The `resources` directory cannot be created in it.
    #[error("cannot create the FMU's resources directory: {0}")]
    ResourcesDir(std::io::Error),
    /// An entry cannot be read while extracting.
    #[error("entry {index} is unreadable: {source}")]
    ExtractEntry {
        /// The entry's index.
        index: usize,
        /// Why.
        source: zip::result::ZipError,
    },
    /// An entry to extract whose name leaves the archive.
    #[error("entry `{0}` leaves the archive")]
    ExtractEscapes(String),
    /// A directory cannot be created while extracting.
    #[error("cannot create {}: {source}", .path.display())]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A file cannot be written while extracting.
    #[error("cannot write {}: {source}", .path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The archive has no binary for this platform under the expected name.
    #[error("the FMU has no `{0}`")]
    NoBinary(String),
}

/// Reads at most `cap` bytes from `r`; `Err` with the cap when there are more.
fn read_capped(r: &mut impl Read, cap: u64, what: &str) -> Result<Vec<u8>, ArchiveError> {
    let mut buf = Vec::new();
    r.take(cap + 1)
        .read_to_end(&mut buf)
        .map_err(|source| ArchiveError::Read {
            what: what.to_string(),
            source,
        })?;
    if buf.len() as u64 > cap {
        return Err(ArchiveError::TooLarge {
            what: what.to_string(),
            cap,
        });
    }
    Ok(buf)
}

impl Archive {
    /// Opens the FMU at `path`: a zip of at most [`MAX_FMU_BYTES`] with at most
    /// [`MAX_ZIP_ENTRIES`] entries, none of them outside the archive's root, and a
    /// `modelDescription.xml` of at most [`MAX_MODEL_DESCRIPTION_BYTES`] in UTF-8.
    pub fn open(path: &Path) -> Result<Archive, ArchiveError> {
        use crate::scenario::{OpenError, open_regular_file};
        let (f, _) = open_regular_file(path).map_err(|e| match e {
            OpenError::NotRegular => ArchiveError::NotRegular(path.to_path_buf()),
            OpenError::Io(source) => ArchiveError::Open {
                path: path.to_path_buf(),
                source,
            },
        })?;
        let bytes = read_capped(&mut &f, MAX_FMU_BYTES, &format!("FMU {}", path.display()))?;
        let mut zip = zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|source| {
            ArchiveError::NotZip {
                path: path.to_path_buf(),
                source,
            }
        })?;
        if zip.len() > MAX_ZIP_ENTRIES {
            return Err(ArchiveError::TooManyEntries {
                path: path.to_path_buf(),
                entries: zip.len(),
            });
        }
        for i in 0..zip.len() {
            let e = zip.by_index_raw(i).map_err(|source| ArchiveError::Entry {
                path: path.to_path_buf(),
                index: i,
                source,
            })?;
            if e.enclosed_name().is_none() {
                return Err(ArchiveError::Escapes {
                    path: path.to_path_buf(),
                    name: e.name().to_string(),
                });
            }
        }
        let md = {
            let mut e = zip
                .by_name("modelDescription.xml")
                .map_err(|_| ArchiveError::NoModelDescription(path.to_path_buf()))?;
            read_capped(&mut e, MAX_MODEL_DESCRIPTION_BYTES, "modelDescription.xml")?
        };
        let model_description = String::from_utf8(md).map_err(|_| ArchiveError::NotUtf8)?;
        Ok(Archive {
            zip,
            model_description,
        })
    }

    /// Whether the archive holds a file named `name`.
    pub fn has(&self, name: &str) -> bool {
        self.zip.index_for_name(name).is_some()
    }

    /// Extracts `binary` (an entry name) and everything under `resources/` into a new
    /// temporary directory, at most [`MAX_EXTRACTED_BYTES`] in all.
    pub fn extract(&mut self, binary: &str) -> Result<Extracted, ArchiveError> {
        let dir = tempfile::Builder::new()
            .prefix("kairos-fmu-")
            .tempdir()
            .map_err(ArchiveError::TempDir)?;
        std::fs::create_dir_all(dir.path().join("resources"))
            .map_err(ArchiveError::ResourcesDir)?;
        let mut left = MAX_EXTRACTED_BYTES;
        for i in 0..self.zip.len() {
            let mut e = self
                .zip
                .by_index(i)
                .map_err(|source| ArchiveError::ExtractEntry { index: i, source })?;
            let name = e.name().to_string();
            if !(name == binary || name.starts_with("resources/")) {
                continue;
            }
            let Some(rel) = e.enclosed_name() else {
                return Err(ArchiveError::ExtractEscapes(name));
            };
            let to = dir.path().join(rel);
            if e.is_dir() {
                std::fs::create_dir_all(&to).map_err(|source| ArchiveError::CreateDir {
                    path: to.clone(),
                    source,
                })?;
                continue;
            }
            if let Some(p) = to.parent() {
                std::fs::create_dir_all(p).map_err(|source| ArchiveError::CreateDir {
                    path: p.to_path_buf(),
                    source,
                })?;
            }
            let data = read_capped(
                &mut e,
                left,
                &format!("the extracted FMU (at `{name}`; {MAX_EXTRACTED_BYTES} bytes in all)"),
            )?;
            left -= data.len() as u64;
            let write = |source| ArchiveError::Write {
                path: to.clone(),
                source,
            };
            let mut f = std::fs::File::create(&to).map_err(write)?;
            f.write_all(&data).map_err(write)?;
        }
        let path = dir.path().join(binary);
        if !path.is_file() {
            return Err(ArchiveError::NoBinary(binary.to_string()));
        }
        Ok(Extracted { dir, binary: path })
    }
}
