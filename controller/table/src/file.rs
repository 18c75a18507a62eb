//! The gain-table file: read and decoded, or encoded and written atomically. Errors name the
//! file.

use crate::codec::{
    DecodeError, EncodeError, HEADER_BYTES, MAX_PAYLOAD_BYTES, check_payload_len, decode_header,
    decode_payload, encode,
};
use crate::types::GainTable;
use std::io::{Read as _, Write as _};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// Why a gain-table file was not read ([`read_file`]).
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot read {}: {error}", .path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{}: {error}", .path.display())]
    Decode { path: PathBuf, error: DecodeError },
}

/// Why a gain-table file was not written ([`write_file`]).
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    #[error("{}: {error}", .path.display())]
    Encode { path: PathBuf, error: EncodeError },
    /// A step of the atomic write failed (`action`: create, write, flush, rename the temporary
    /// file onto, flush the directory).
    #[error("cannot {action} {}: {error}", .path.display())]
    Io {
        action: &'static str,
        path: PathBuf,
        error: std::io::Error,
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
        error: e,
    })?;
    let io = |action: &'static str, p: &Path| {
        let p = p.to_owned();
        move |error| WriteError::Io {
            action,
            path: p,
            error,
        }
    };
    let Some(name) = path.file_name() else {
        return Err(WriteError::Io {
            action: "write",
            path: path.to_owned(),
            error: std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file name"),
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
///
/// The header is read first, alone: a file that is not a gain table (a wrong magic: any other
/// file, `/dev/zero`, a huge sparse file) is refused after its first [`HEADER_BYTES`] bytes, and
/// the payload length it states is compared with the file's size (truncated, trailing bytes)
/// and with [`MAX_PAYLOAD_BYTES`] before the payload is read. The payload is then read through
/// `Read::take`, so a file without a size (a device, a FIFO) or one growing meanwhile is read
/// no further than the stated length and one byte.
pub fn read_file(path: &Path) -> Result<GainTable, ReadError> {
    let io = |error| ReadError::Io {
        path: path.to_owned(),
        error,
    };
    let bad = |error| ReadError::Decode {
        path: path.to_owned(),
        error,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let meta = file.metadata().map_err(io)?;
    let mut reader = std::io::BufReader::new(file);
    let mut head = Vec::with_capacity(HEADER_BYTES);
    (&mut reader)
        .take(HEADER_BYTES as u64)
        .read_to_end(&mut head)
        .map_err(io)?;
    let header = decode_header(&head).map_err(bad)?;
    if meta.is_file() {
        let available = meta.len().saturating_sub(HEADER_BYTES as u64);
        check_payload_len(header.payload_len, available).map_err(bad)?;
    } else if header.payload_len > MAX_PAYLOAD_BYTES {
        return Err(bad(DecodeError::TooLarge {
            len: header.payload_len,
            max: MAX_PAYLOAD_BYTES,
        }));
    }
    // At most MAX_PAYLOAD_BYTES, and for a regular file no more than it holds.
    let stated = header.payload_len;
    let capacity = if meta.is_file() {
        stated
    } else {
        stated.min(1 << 20)
    };
    let mut payload = Vec::with_capacity(usize::try_from(capacity).unwrap_or(0));
    reader
        .take(stated.saturating_add(1))
        .read_to_end(&mut payload)
        .map_err(io)?;
    // The file changed since its size was read, or has no size.
    check_payload_len(stated, payload.len() as u64).map_err(bad)?;
    decode_payload(&header, &payload).map_err(bad)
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
                error: EncodeError::Invalid(InvalidTable::ArrayLength { array: "u_ff", .. }),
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
            matches!(&err, ReadError::Decode { path: p, error }
                if p == &path && matches!(error, DecodeError::Checksum { .. })),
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

    /// What `table info` meets: nothing of a file that is not a gain table is read past its
    /// header, and a header's length is compared with the file's size before the payload.
    #[test]
    fn a_file_that_is_not_a_table_is_refused_from_its_header() {
        let dir = TempDir::new("not-a-table");

        // /dev/zero: 24 zero bytes, a wrong magic.
        let err = read_file(Path::new("/dev/zero")).unwrap_err();
        assert_eq!(
            err.to_string(),
            "/dev/zero: not a gain table: the file starts with \"\\0\\0\\0\\0\\0\\0\\0\\0\" instead of \"RCTLGAIN\""
        );

        // A 3 GB sparse file (nothing of it is written or read but its header).
        let sparse = dir.0.join("sparse.gains");
        std::fs::File::create(&sparse)
            .unwrap()
            .set_len(3 << 30)
            .unwrap();
        let err = read_file(&sparse).unwrap_err();
        assert!(
            matches!(&err, ReadError::Decode { error: DecodeError::BadMagic { found }, .. } if found == &[0; 8]),
            "{err:?}"
        );

        // A text file.
        let text = dir.0.join("config.gains");
        std::fs::write(&text, "[plant]\npreset = \"xy-table\"\n").unwrap();
        let err = read_file(&text).unwrap_err();
        assert!(
            err.to_string()
                .ends_with("config.gains: not a gain table: the file starts with \"[plant]\\n\" instead of \"RCTLGAIN\""),
            "{err}"
        );

        // Shorter than a header.
        let short = dir.0.join("short.gains");
        std::fs::write(&short, b"RCTLGAIN").unwrap();
        assert!(matches!(
            read_file(&short).unwrap_err(),
            ReadError::Decode {
                error: DecodeError::TooShort { len: 8 },
                ..
            }
        ));
    }

    #[test]
    fn a_stated_length_other_than_the_files_is_refused_before_the_payload() {
        let dir = TempDir::new("length");
        let bytes = encode(&sample()).unwrap();
        let payload = (bytes.len() - HEADER_BYTES) as u64;

        // The header states 1 GiB; the file is the real table's size (payload not read).
        let mut long = bytes.clone();
        long[12..20].copy_from_slice(&(1u64 << 30).to_le_bytes());
        let path = dir.0.join("long.gains");
        std::fs::write(&path, &long).unwrap();
        let err = read_file(&path).unwrap_err();
        assert!(
            matches!(&err, ReadError::Decode { error: DecodeError::Truncated { stated, found }, .. }
                if *stated == 1 << 30 && *found == payload),
            "{err:?}"
        );
        assert!(
            err.to_string().ends_with(&format!(
                "long.gains: truncated: the header states a 1073741824-byte payload, only {payload} bytes follow it"
            )),
            "{err}"
        );

        // The right header in a file grown sparse to 3 GB: trailing bytes, said at once.
        let grown = dir.0.join("grown.gains");
        std::fs::write(&grown, &bytes).unwrap();
        let f = std::fs::OpenOptions::new()
            .write(true)
            .open(&grown)
            .unwrap();
        f.set_len(3 << 30).unwrap();
        let err = read_file(&grown).unwrap_err();
        assert!(
            matches!(&err, ReadError::Decode { error: DecodeError::Trailing { stated, extra }, .. }
                if *stated == payload && *extra == (3 << 30) - bytes.len() as u64),
            "{err:?}"
        );

        // A header stating more than the limit, in a file that long (sparse): over the limit.
        let mut huge = bytes.clone();
        let stated = MAX_PAYLOAD_BYTES + 1;
        huge[12..20].copy_from_slice(&stated.to_le_bytes());
        let path = dir.0.join("huge.gains");
        std::fs::write(&path, &huge[..HEADER_BYTES]).unwrap();
        let f = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
        f.set_len(HEADER_BYTES as u64 + stated).unwrap();
        let err = read_file(&path).unwrap_err();
        assert!(
            matches!(&err, ReadError::Decode { error: DecodeError::TooLarge { len, .. }, .. } if *len == stated),
            "{err:?}"
        );
    }

    /// The binaries print anyhow's chain (`{:#}`): the OS error of a missing table appears in
    /// it exactly once (it is in the message, not also the error's `source()`).
    #[test]
    fn a_missing_table_prints_its_os_error_once() {
        let dir = TempDir::new("missing-once");
        let path = dir.0.join("missing.gains");
        let os = std::io::Error::from_raw_os_error(2).to_string();
        let err = read_file(&path).unwrap_err();
        assert!(std::error::Error::source(&err).is_none());
        let chained = format!("{:#}", anyhow::Error::new(err).context("table info"));
        assert_eq!(chained.matches(&os).count(), 1, "{chained}");
        assert_eq!(
            chained,
            format!("table info: cannot read {}: {os}", path.display())
        );

        // A decode error too: its text once.
        let corrupt = dir.0.join("corrupt.gains");
        std::fs::write(&corrupt, b"RCTLGAIN\x07\0\0\0").unwrap();
        let chained = format!("{:#}", anyhow::Error::new(read_file(&corrupt).unwrap_err()));
        assert_eq!(chained.matches("format version 7").count(), 1, "{chained}");
    }
}
