//! The gain-table file: read and decoded, or encoded and written atomically. Errors name the
//! file.

use crate::codec::{DecodeError, EncodeError, decode, encode};
use crate::types::GainTable;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Why a gain-table file was not read ([`read_file`]).
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot read {}: {source}", .path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {source}", .path.display())]
    Decode { path: PathBuf, source: DecodeError },
}

/// Why a gain-table file was not written ([`write_file`]).
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("{}: {source}", .path.display())]
    Encode { path: PathBuf, source: EncodeError },
    /// A step of the atomic write failed (`action`: create, write, flush, rename the temporary
    /// file onto, flush the directory).
    #[error("cannot {action} {}: {source}", .path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Distinguishes the temporary files of concurrent writers in one process.
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Writes a table to `path` atomically: encodes it (validating it), writes a temporary file in
/// the same directory, flushes it to disk and renames it over `path`, so a reader sees either
/// the old file or the whole new one, never a half-written table.
pub fn write_file(path: &Path, table: &GainTable) -> Result<(), WriteError> {
    let bytes = encode(table).map_err(|e| WriteError::Encode {
        path: path.to_owned(),
        source: e,
    })?;
    let io = |action: &'static str, p: &Path| {
        let p = p.to_owned();
        move |source| WriteError::Io {
            action,
            path: p,
            source,
        }
    };
    let Some(name) = path.file_name() else {
        return Err(WriteError::Io {
            action: "write",
            path: path.to_owned(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file name"),
        });
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut temp_name = std::ffi::OsString::from(".");
    temp_name.push(name);
    temp_name.push(format!(
        ".tmp-{}-{}",
        std::process::id(),
        TEMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let temp = dir.join(temp_name);
    let written = (|| {
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&temp)
            .map_err(io("create", &temp))?;
        file.write_all(&bytes).map_err(io("write", &temp))?;
        file.sync_all().map_err(io("flush", &temp))?;
        drop(file);
        std::fs::rename(&temp, path).map_err(io("rename the temporary file onto", path))
    })();
    if let Err(e) = written {
        // Best effort: the temporary file may not exist (creation failed).
        let _ = std::fs::remove_file(&temp);
        return Err(e);
    }
    // Make the rename itself durable.
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io("flush the directory", dir))?;
    Ok(())
}

/// Reads and decodes a gain-table file. Errors name the file.
pub fn read_file(path: &Path) -> Result<GainTable, ReadError> {
    let bytes = std::fs::read(path).map_err(|source| ReadError::Io {
        path: path.to_owned(),
        source,
    })?;
    decode(&bytes).map_err(|source| ReadError::Decode {
        path: path.to_owned(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{DecodeError, EncodeError, encode};
    use crate::testing::{TempDir, sample};
    use crate::validate::InvalidTable;

    #[test]
    fn round_trip_through_a_file_leaves_no_temporary_file() {
        let dir = TempDir::new("roundtrip");
        let path = dir.0.join("design.gains");
        let table = sample();
        write_file(&path, &table).unwrap();
        assert_eq!(read_file(&path).unwrap(), table);

        // Overwriting replaces the whole file.
        let mut other = sample();
        other.header.model = "ibm7535".to_owned();
        other.periods.truncate(1);
        write_file(&path, &other).unwrap();
        assert_eq!(read_file(&path).unwrap(), other);

        let names: Vec<_> = std::fs::read_dir(&dir.0)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("design.gains")]);
    }

    #[test]
    fn write_file_refuses_an_invalid_table_and_writes_nothing() {
        let dir = TempDir::new("invalid");
        let path = dir.0.join("bad.gains");
        let mut table = sample();
        table.periods[1].u_ff.pop();
        let err = write_file(&path, &table).unwrap_err();
        assert!(matches!(
            &err,
            WriteError::Encode {
                source: EncodeError::Invalid(InvalidTable::ArrayLength { array: "u_ff", .. }),
                ..
            }
        ));
        assert!(err.to_string().contains("bad.gains"), "{err}");
        assert_eq!(std::fs::read_dir(&dir.0).unwrap().count(), 0);
    }

    #[test]
    fn file_errors_name_the_file() {
        let dir = TempDir::new("errors");
        let missing = dir.0.join("missing.gains");
        let err = read_file(&missing).unwrap_err();
        assert!(matches!(err, ReadError::Io { .. }), "{err:?}");
        assert!(err.to_string().contains("missing.gains"), "{err}");

        let path = dir.0.join("corrupt.gains");
        let mut bytes = encode(&sample()).unwrap();
        let last = bytes.len() - 1;
        bytes[last] ^= 0x10;
        std::fs::write(&path, &bytes).unwrap();
        let err = read_file(&path).unwrap_err();
        assert!(
            matches!(&err, ReadError::Decode { path: p, source }
                if p == &path && matches!(source, DecodeError::Checksum { .. })),
            "{err:?}"
        );
        let message = err.to_string();
        assert!(message.contains("corrupt.gains"), "{message}");
        assert!(message.contains("corrupted: checksum"), "{message}");

        let err = write_file(&dir.0.join("no-such-dir").join("x.gains"), &sample()).unwrap_err();
        assert!(
            matches!(
                err,
                WriteError::Io {
                    action: "create",
                    ..
                }
            ),
            "{err:?}"
        );
        assert!(err.to_string().contains("no-such-dir"), "{err}");
    }
}
