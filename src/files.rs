//! Reading and writing the command line's JSON files.
//!
//! Every read error names the file and the line (and column where there is one); every write
//! goes to a temporary file beside the target that is renamed into place only once complete,
//! so a failed command never leaves a partial output.

use std::fmt::Display;
use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;

/// An input or output file problem, located.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
    /// The content is wrong at a known place.
    #[error("{path}:{line}:{column}: {message}")]
    At {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong.
        message: String,
    },
    /// The content is wrong, but not at one place (e.g. a missing field).
    #[error("{path}: {message}")]
    Content {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
}

/// The text of `path`.
pub fn read_text(path: &Path) -> Result<String, FileError> {
    fs::read_to_string(path).map_err(|source| FileError::Io {
        path: path.to_owned(),
        source,
    })
}

fn serde_error(path: &Path, line_offset: usize, e: &serde_json::Error) -> FileError {
    // serde_json's Display appends " at line L column C"; keep the message, place it ourselves.
    let text = e.to_string();
    let message = text
        .rsplit_once(" at line ")
        .map_or(text.as_str(), |(m, _)| m)
        .to_owned();
    FileError::At {
        path: path.to_owned(),
        line: line_offset + e.line().max(1),
        column: e.column().max(1),
        message,
    }
}

/// A JSON document read from `path`, with its text (for locating keys in later checks).
pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<(T, String), FileError> {
    let text = read_text(path)?;
    let value = serde_json::from_str(&text).map_err(|e| serde_error(path, 0, &e))?;
    Ok((value, text))
}

/// A JSON-lines file: one document per non-blank line, each with its 1-based line number.
pub fn read_jsonl<T: DeserializeOwned>(path: &Path) -> Result<Vec<(usize, T)>, FileError> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let value = serde_json::from_str(line).map_err(|e| serde_error(path, i, &e))?;
        out.push((i + 1, value));
    }
    if out.is_empty() {
        return Err(FileError::Content {
            path: path.to_owned(),
            message: "the file has no records (expected one JSON object per line)".to_owned(),
        });
    }
    Ok(out)
}

/// An error about `key` of the JSON document `text` read from `path`, placed at the line and
/// column where the key first appears (or unplaced if it does not).
pub fn key_error(path: &Path, text: &str, key: &str, message: impl Display) -> FileError {
    nth_key_error(path, text, key, 0, message)
}

/// Like [`key_error`], placed at the `n`-th (0-based) appearance of the key, e.g. the `class`
/// of the n-th detection.
pub fn nth_key_error(path: &Path, text: &str, key: &str, n: usize, message: impl Display) -> FileError {
    let needle = format!("\"{key}\"");
    match text.match_indices(&needle).nth(n).map(|(offset, _)| offset) {
        Some(offset) => {
            let before = &text[..offset];
            let line = before.matches('\n').count() + 1;
            let column = offset - before.rfind('\n').map_or(0, |p| p + 1) + 1;
            FileError::At {
                path: path.to_owned(),
                line,
                column,
                message: format!("`{key}`: {message}"),
            }
        }
        None => FileError::Content {
            path: path.to_owned(),
            message: format!("`{key}`: {message}"),
        },
    }
}

/// The temporary file next to `path` that an atomic write goes to before it is renamed
/// into place (hidden, and unique to this process).
pub fn temporary_path(path: &Path) -> PathBuf {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    dir.join(format!(".{name}.{}.tmp", std::process::id()))
}

/// Writes `bytes` to `path` atomically: a temporary file in the same directory, renamed into
/// place when complete.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    let io = |source| FileError::Io {
        path: path.to_owned(),
        source,
    };
    let tmp = temporary_path(path);
    let result = (|| {
        let mut file = fs::File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.map_err(io)
}

/// Writes `value` as one JSON document.
pub fn write_json(path: &Path, value: &impl Serialize) -> Result<(), FileError> {
    let mut bytes = serde_json::to_vec(value).map_err(|e| FileError::Content {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    bytes.push(b'\n');
    write_atomic(path, &bytes)
}

/// Writes `values` as JSON lines.
pub fn write_jsonl<T: Serialize>(path: &Path, values: &[T]) -> Result<(), FileError> {
    let mut bytes = Vec::new();
    for value in values {
        serde_json::to_writer(&mut bytes, value).map_err(|e| FileError::Content {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        bytes.push(b'\n');
    }
    write_atomic(path, &bytes)
}
