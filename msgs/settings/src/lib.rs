//! The vocabulary of validated configs that every crate of the pair shares, and nothing else:
//! the errors that name a file, a field and the defect ([`ConfigError`], [`FieldError`]),
//! durations written with their unit, the TOML error turned into one line, and the real-time
//! request of a loop ([`RtRequest`], applied by `bus::rtsetup`).
//!
//! Knows nothing about the bus, the models or the controller.

use serde::{Deserialize, Deserializer};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A config that cannot be used, with where and why.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Not read: missing, unreadable, over [`MAX_CONFIG_BYTES`] or not UTF-8.
    #[error(transparent)]
    Read(#[from] FileError),
    /// Syntax errors, unknown fields, wrong types (the message names the key and the line).
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    /// A value that parses but cannot be used.
    #[error("{file}: field `{field}`: {reason}")]
    Invalid {
        file: PathBuf,
        field: String,
        reason: String,
    },
}

/// A field-level defect before the file name is attached.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldError {
    pub field: String,
    pub reason: String,
}

impl FieldError {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }

    pub fn in_file(self, file: &Path) -> ConfigError {
        ConfigError::Invalid {
            file: file.to_path_buf(),
            field: self.field,
            reason: self.reason,
        }
    }
}

/// Parse a duration written as a string with its unit (`"100ms"`, `"1.5s"`, `"250us"`).
pub fn de_duration<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
    let s = String::deserialize(d)?;
    if s.trim().starts_with('-') {
        return Err(serde::de::Error::custom(format!(
            "invalid duration {:?}: a duration is negative, it must be positive",
            clip(&s)
        )));
    }
    humantime::parse_duration(s.trim()).map_err(|e| {
        serde::de::Error::custom(format!(
            "invalid duration {:?}: {e} (write a number with a unit, e.g. \"100ms\")",
            clip(&s)
        ))
    })
}

/// A time on a command line: a number of seconds (`1.5`) or a duration with its unit
/// (`"1.5s"`, `"250ms"`), non-negative and finite.
pub fn parse_seconds(s: &str) -> Result<f64, String> {
    let t = s.trim();
    let v = match t.parse::<f64>() {
        Ok(v) => v,
        Err(_) => humantime::parse_duration(t)
            .map(|d| d.as_secs_f64())
            .map_err(|e| {
                format!(
                    "{:?} is not a time: {e} (a number of seconds, or a duration such as \"1.5s\" or \"250ms\")",
                    clip(s)
                )
            })?,
    };
    if !v.is_finite() || v < 0.0 {
        return Err(format!(
            "{:?} is not a time: it must be a finite number of seconds, 0 or more",
            clip(s)
        ));
    }
    Ok(v)
}

/// Optional variant of [`de_duration`].
pub fn de_opt_duration<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Duration>, D::Error> {
    de_duration(d).map(Some)
}

/// Whether `name` is a valid instance name: 1 to 64 characters, ASCII letters, digits, `-` and
/// `_` (it names the bus's files, the control socket and the fleet's keys).
pub fn instance_name_ok(name: &str) -> bool {
    !name.is_empty()
        && name.len() <= 64
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
}

/// The largest config file read (TOML: a pair config, a plant config, a `jitter-test` config,
/// the copy in a run directory), 1 MiB. The shipped configs are under 6 KiB; a config is a
/// few sections of scalars and small arrays (at most 8 states), so anything near the limit is
/// not a config. Checked on the file's size before it is read, and the read itself stops
/// after the limit (a FIFO, `/dev/zero`, a file growing meanwhile).
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

/// The most characters of outside text an error message quotes (a TOML source line, a value
/// echoed back, an unknown key); longer text is cut with an ellipsis ([`clip`]).
pub const MAX_QUOTE_CHARS: usize = 80;

/// Why a file of outside input was not read whole ([`read_bounded`], [`read_text_bounded`]).
///
/// The cause is in the message and not the error's `source()` (the workspace's convention,
/// ARCHITECTURE.md "Errors"): printed with `{e}` or through anyhow's `{e:#}` it appears once.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    /// The file could not be opened or read.
    #[error("{}: cannot read: {error}", .path.display())]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    /// The file is larger than the reader's limit: by its size (`size_bytes`), or, for a file
    /// whose size says nothing (a device, a FIFO, a file still growing), by what the read found
    /// after the limit (`size_bytes` is `None`). Nothing of it was parsed.
    #[error("{}: {}", .path.display(), show_too_large(*.size_bytes, *.max_bytes, .what))]
    TooLarge {
        path: PathBuf,
        /// What the file should be (`"a config file"`, `"a trajectory file"`, ...).
        what: &'static str,
        size_bytes: Option<u64>,
        max_bytes: u64,
    },
    /// A text file that is not UTF-8.
    #[error("{}: not UTF-8 text (invalid byte at offset {offset}): not {what}", .path.display())]
    NotText {
        path: PathBuf,
        what: &'static str,
        offset: usize,
    },
}

fn show_too_large(size: Option<u64>, max: u64, what: &str) -> String {
    match size {
        Some(s) => {
            format!("{s} bytes, over the {max}-byte limit of {what}: refused without reading it")
        }
        None => format!(
            "more than the {max}-byte limit of {what}: the read stopped there and refused it"
        ),
    }
}

/// Read a whole file of at most `max_bytes` bytes: its size is compared with the limit before
/// anything is read, and the read goes through `Read::take(max_bytes + 1)`, so a file that
/// says nothing of its size (`/dev/zero`, a FIFO) or grows meanwhile is refused after the limit
/// too. `what` names the kind of file in the error (`"a config file"`).
pub fn read_bounded(path: &Path, what: &'static str, max_bytes: u64) -> Result<Vec<u8>, FileError> {
    use std::io::Read as _;
    let io = |error| FileError::Io {
        path: path.to_path_buf(),
        error,
    };
    let too_large = |size_bytes| FileError::TooLarge {
        path: path.to_path_buf(),
        what,
        size_bytes,
        max_bytes,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let meta = file.metadata().map_err(io)?;
    if meta.is_file() && meta.len() > max_bytes {
        return Err(too_large(Some(meta.len())));
    }
    let expected = if meta.is_file() { meta.len() } else { 0 };
    let mut bytes = Vec::with_capacity(usize::try_from(expected).unwrap_or(0));
    file.take(max_bytes.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > max_bytes {
        return Err(too_large(None));
    }
    Ok(bytes)
}

/// [`read_bounded`] of a text file: the bytes must be UTF-8.
pub fn read_text_bounded(
    path: &Path,
    what: &'static str,
    max_bytes: u64,
) -> Result<String, FileError> {
    let bytes = read_bounded(path, what, max_bytes)?;
    String::from_utf8(bytes).map_err(|e| FileError::NotText {
        path: path.to_path_buf(),
        what,
        offset: e.utf8_error().valid_up_to(),
    })
}

/// Read a config file (at most [`MAX_CONFIG_BYTES`]), attaching its name to read errors.
pub fn read_file(path: &Path) -> Result<String, ConfigError> {
    Ok(read_text_bounded(path, "a config file", MAX_CONFIG_BYTES)?)
}

/// At most [`MAX_QUOTE_CHARS`] characters of `text`, cut with an ellipsis ("…") when longer.
pub fn clip(text: &str) -> std::borrow::Cow<'_, str> {
    clip_to(text, MAX_QUOTE_CHARS)
}

/// At most `max` characters of `text`, cut with an ellipsis when longer.
pub fn clip_to(text: &str, max: usize) -> std::borrow::Cow<'_, str> {
    match text.char_indices().nth(max) {
        None => std::borrow::Cow::Borrowed(text),
        Some((end, _)) => std::borrow::Cow::Owned(format!("{}…", &text[..end])),
    }
}

/// An error message of a parser (toml, serde_json) with every quoted piece (between `"`, or
/// between backticks) longer than [`MAX_QUOTE_CHARS`] cut with an ellipsis, and the whole at
/// most 4 × [`MAX_QUOTE_CHARS`] characters: such messages echo the offending key or string
/// value back whole, however long it is.
pub fn clip_message(message: &str) -> String {
    let mut out = String::with_capacity(message.len().min(4 * MAX_QUOTE_CHARS + 8));
    let mut rest = message;
    while let Some(open) = rest.find(['"', '`']) {
        let quote = rest[open..].chars().next().unwrap_or('"');
        out.push_str(&rest[..=open]);
        let after = &rest[open + 1..];
        match after.find(quote) {
            Some(close) => {
                out.push_str(&clip(&after[..close]));
                out.push(quote);
                rest = &after[close + 1..];
            }
            None => {
                out.push_str(&clip(after));
                rest = "";
            }
        }
    }
    out.push_str(rest);
    clip_to(&out, 4 * MAX_QUOTE_CHARS).into_owned()
}

/// Turn a TOML error into a one-line message that names the key, line and column. The source
/// line it quotes is at most [`MAX_QUOTE_CHARS`] characters around the column (an ellipsis
/// where it is cut), and so is every piece of text the parser's message quotes.
pub fn parse_error(path: &Path, text: &str, e: &toml::de::Error) -> ConfigError {
    ConfigError::Parse {
        file: path.to_path_buf(),
        message: toml_message(text, e),
    }
}

/// The message of [`parse_error`] without the file: `line L, column C (`the line`): what`, the
/// quotes clipped (for a reader that names the file itself).
pub fn toml_message(text: &str, e: &toml::de::Error) -> String {
    let mut message = clip_message(e.message().trim());
    if let Some(span) = e.span() {
        let start = floor_char_boundary(text, span.start.min(text.len()));
        let line_start = text[..start].rfind('\n').map_or(0, |p| p + 1);
        let line_end = text[start..].find('\n').map_or(text.len(), |p| start + p);
        let line_no = text[..start].matches('\n').count() + 1;
        let col = text[line_start..start].chars().count() + 1;
        let source_line = quote_around(&text[line_start..line_end], start - line_start);
        message = format!("line {line_no}, column {col} (`{source_line}`): {message}");
    }
    message
}

/// The largest char boundary of `text` at or before `i`.
fn floor_char_boundary(text: &str, mut i: usize) -> usize {
    while !text.is_char_boundary(i) {
        i -= 1;
    }
    i
}

/// At most [`MAX_QUOTE_CHARS`] characters of a (trimmed) line, around byte `at`: the line
/// itself when short, else a window that keeps `at` in view, with an ellipsis on each side cut.
fn quote_around(line: &str, at: usize) -> String {
    let line_trimmed = line.trim_start();
    let at = at.saturating_sub(line.len() - line_trimmed.len());
    let line = line_trimmed.trim_end();
    if line.chars().count() <= MAX_QUOTE_CHARS {
        return line.to_string();
    }
    let at = floor_char_boundary(line, at.min(line.len()));
    // A window of MAX_QUOTE_CHARS characters starting a quarter before `at`.
    let before: Vec<(usize, char)> = line[..at].char_indices().collect();
    let lead = MAX_QUOTE_CHARS / 4;
    let start = before.len().checked_sub(lead).map_or(0, |i| before[i].0);
    let window = &line[start..];
    let cut = clip(window);
    let head = if start > 0 { "…" } else { "" };
    format!("{head}{cut}")
}

/// `[plant.rt]` / `[controller.rt]`.
#[derive(Debug, Clone, Default, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtRequest {
    /// Lock all current and future pages in memory.
    #[serde(default)]
    pub mlockall: bool,
    /// SCHED_FIFO with this priority (1-99).
    #[serde(default)]
    pub priority: Option<u8>,
    /// Pin the loop thread to this CPU.
    #[serde(default)]
    pub cpu: Option<usize>,
    /// Refuse to run when a step asked for is refused (`--require-rt`); without it the
    /// process runs on without that step and says so (a WARN, the summary's `rt_setup`).
    #[serde(default)]
    pub require: bool,
}

impl RtRequest {
    /// Check the values; the field names are given relative to `section` (e.g. `plant.rt`).
    pub fn validate(&self, section: &str) -> Result<(), FieldError> {
        if let Some(p) = self.priority
            && !(1..=99).contains(&p)
        {
            return Err(FieldError::new(
                format!("{section}.priority"),
                format!("SCHED_FIFO priorities are 1 to 99, got {p}"),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_time_is_seconds_or_a_duration_with_its_unit() {
        assert_eq!(parse_seconds("1.5"), Ok(1.5));
        assert_eq!(parse_seconds("1.5s"), Ok(1.5));
        assert_eq!(parse_seconds("250ms"), Ok(0.25));
        assert_eq!(parse_seconds(" 2 "), Ok(2.0));
        for bad in ["-1", "NaN", "inf", "1.5 parsecs", ""] {
            let e = parse_seconds(bad).unwrap_err();
            assert!(e.contains("is not a time"), "{bad}: {e}");
        }
    }

    /// A scratch directory of one test, removed at the end.
    struct Scratch(PathBuf);

    impl Scratch {
        fn new(name: &str) -> Self {
            let dir = std::env::temp_dir()
                .join(format!("robotctl-settings-{name}-{}", std::process::id()));
            let _ = std::fs::remove_dir_all(&dir);
            std::fs::create_dir_all(&dir).unwrap();
            Self(dir)
        }
    }

    impl Drop for Scratch {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    #[test]
    fn a_file_over_the_limit_is_refused_by_its_size_and_one_at_the_limit_is_read() {
        let dir = Scratch::new("limit");
        let over = dir.0.join("over.toml");
        // Sparse: no real megabyte is written or read.
        std::fs::File::create(&over)
            .unwrap()
            .set_len(MAX_CONFIG_BYTES + 1)
            .unwrap();
        let err = read_file(&over).unwrap_err();
        assert!(
            matches!(
                err,
                ConfigError::Read(FileError::TooLarge {
                    size_bytes: Some(s),
                    max_bytes: MAX_CONFIG_BYTES,
                    ..
                }) if s == MAX_CONFIG_BYTES + 1
            ),
            "{err:?}"
        );
        assert_eq!(
            err.to_string(),
            format!(
                "{}: 1048577 bytes, over the 1048576-byte limit of a config file: refused without reading it",
                over.display()
            )
        );

        let at = dir.0.join("at.toml");
        std::fs::write(&at, vec![b'#'; MAX_CONFIG_BYTES as usize]).unwrap();
        assert_eq!(read_file(&at).unwrap().len() as u64, MAX_CONFIG_BYTES);
    }

    #[test]
    fn a_device_without_a_size_is_refused_after_the_limit() {
        let err = read_bounded(Path::new("/dev/zero"), "a config file", 4096).unwrap_err();
        assert!(
            matches!(
                err,
                FileError::TooLarge {
                    size_bytes: None,
                    max_bytes: 4096,
                    ..
                }
            ),
            "{err:?}"
        );
        assert_eq!(
            err.to_string(),
            "/dev/zero: more than the 4096-byte limit of a config file: the read stopped there and refused it"
        );
    }

    #[test]
    fn a_file_that_is_not_utf8_is_named_with_the_offset() {
        let dir = Scratch::new("utf8");
        let path = dir.0.join("bin.toml");
        std::fs::write(&path, b"a = 1\n\xff\xfe").unwrap();
        let err = read_file(&path).unwrap_err();
        assert!(
            err.to_string()
                .ends_with(": not UTF-8 text (invalid byte at offset 6): not a config file"),
            "{err}"
        );
    }

    /// The OS error of a missing file appears once through anyhow's chain printer `{:#}` (as
    /// the binaries print), and in the plain `{}` too.
    #[test]
    fn a_missing_file_prints_its_os_error_once() {
        let dir = Scratch::new("missing");
        let path = dir.0.join("missing.toml");
        let err = read_file(&path).unwrap_err();
        let os = std::io::Error::from_raw_os_error(2).to_string();
        assert_eq!(err.to_string().matches(&os).count(), 1, "{err}");
        let chained = format!("{:#}", anyhow::Error::new(err).context("cannot load"));
        assert_eq!(chained.matches(&os).count(), 1, "{chained}");
        assert_eq!(
            chained,
            format!("cannot load: {}: cannot read: {os}", path.display())
        );
    }

    #[test]
    fn a_long_line_is_quoted_clipped_around_the_error() {
        let path = Path::new("long.toml");
        // A comma missing near the end of a 500 kB line.
        let text = format!("[plant]\nx0 = [{}1.0 2.0]\n", "0.0, ".repeat(100_000));
        let Err(e) = toml::from_str::<toml::Table>(&text) else {
            panic!("the missing comma parses");
        };
        let message = parse_error(path, &text, &e).to_string();
        assert!(
            message.chars().count() <= 200,
            "{} chars: {message}",
            message.len()
        );
        assert!(
            message.starts_with("long.toml: line 2, column "),
            "{message}"
        );
        assert!(message.contains('…'), "{message}");

        // A short line is quoted whole.
        let text = "[plant]\npreset = 3 3\n";
        let Err(e) = toml::from_str::<toml::Table>(text) else {
            panic!("`3 3` parses");
        };
        let message = parse_error(path, text, &e).to_string();
        assert!(message.contains("(`preset = 3 3`)"), "{message}");
    }

    #[test]
    fn a_long_key_or_value_in_a_parser_message_is_clipped() {
        let long = "k".repeat(10_000);
        let m = clip_message(&format!("unknown field `{long}`, expected one of `a`, `b`"));
        assert_eq!(
            m,
            format!(
                "unknown field `{}…`, expected one of `a`, `b`",
                "k".repeat(80)
            )
        );
        let m = clip_message(&format!("invalid type: string \"{long}\", expected f64"));
        assert!(m.chars().count() < 130, "{m}");
        assert!(m.ends_with("…\", expected f64"), "{m}");
        // Short messages are unchanged; an unclosed quote is clipped too.
        assert_eq!(clip_message("expected `=`"), "expected `=`");
        assert!(clip_message(&format!("at \"{long}")).chars().count() < 90);
        // Multi-byte text is cut on a character boundary.
        assert_eq!(clip_to("ééé", 2), "éé…");
    }
}
