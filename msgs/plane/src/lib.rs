//! The client side of a daemon's control plane (the server is `controller::plane`): where the
//! sockets are, the request lines `ctl` sends, one request and its reply, the pairs that have a
//! socket on this host, and the replies rendered for a person ([`text`]).
//!
//! Shared by `controller ctl` and the fleet bridge (`robotctl-bridge`), which talks to each
//! daemon of its own uid through this socket, so the daemon's uid check stays where it is. No
//! tokio, no bus: a blocking exchange on a `std` Unix socket.
//!
//! - Socket: `$XDG_RUNTIME_DIR/robotctl/<instance>.sock`; where `XDG_RUNTIME_DIR` is unset,
//!   `/tmp/robotctl-<uid>/<instance>.sock` ([`socket_dir`], [`socket_path`]).
//! - Request: `{"id": n, "req": "...", "args": {...}}`; reply `{"id": n, "ok": true, "result":
//!   ...}` or `{"id": n, "ok": false, "error": {"code": "...", "message": "..."}}`, one line
//!   each ([`request_line`], [`request`]).

pub mod text;

use std::path::{Path, PathBuf};
use std::time::Duration;

/// The directory name of the sockets under `$XDG_RUNTIME_DIR` (the bus's service prefix too:
/// asserted equal in `controller::plane`).
pub const SOCKET_DIR_NAME: &str = "robotctl";

/// The requests a client may send, in the order `ctl --help` names them.
pub const REQUESTS: &str =
    "status, stats, set-period, arm, disarm, start, hold, stop, record, subscribe";

/// What is wrong with a request a person asked for (before anything is sent).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RequestLineError {
    #[error("stats takes only `buckets` (the raw histogram buckets too), got {0:?}")]
    StatsArgument(String),
    #[error("{request} takes no argument (got {arg:?})")]
    NoArgument { request: String, arg: String },
    #[error("{0} wants an argument: set-period a duration (`60ms`), record `start` or `stop`")]
    MissingArgument(String),
}

/// The directory of the sockets: `$XDG_RUNTIME_DIR/robotctl`, or `/tmp/robotctl-<uid>`.
pub fn socket_dir() -> PathBuf {
    match std::env::var_os("XDG_RUNTIME_DIR") {
        Some(d) if !d.is_empty() => PathBuf::from(d).join(SOCKET_DIR_NAME),
        _ => std::env::temp_dir().join(format!(
            "{SOCKET_DIR_NAME}-{}",
            nix::unistd::geteuid().as_raw()
        )),
    }
}

/// The socket of an instance.
pub fn socket_path(instance: &str) -> PathBuf {
    socket_dir().join(format!("{instance}.sock"))
}

/// The instances with a socket in `dir` (sorted; names that are not valid instance names are
/// left out). A socket may be left by a daemon that is gone: a connection tells.
pub fn instances_in(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter_map(|e| {
                    e.file_name()
                        .to_str()
                        .and_then(|n| n.strip_suffix(".sock"))
                        .filter(|n| settings::instance_name_ok(n))
                        .map(str::to_string)
                })
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    names
}

/// The request line for `request` and its argument as a person gives them on a command line
/// (`set-period 60ms`, `record start`, `stats buckets`), with id `id`; without the newline.
/// Which requests exist, and whether a period is one of the daemon's, the daemon checks.
pub fn request_line(id: u64, request: &str, arg: Option<&str>) -> Result<String, RequestLineError> {
    use serde_json::json;
    let args = match (request, arg) {
        ("set-period", Some(p)) => json!({ "period": p }),
        ("record", Some(a)) => json!({ "action": a }),
        ("set-period" | "record", None) => {
            return Err(RequestLineError::MissingArgument(request.to_string()));
        }
        ("stats", Some(a)) if a == "buckets" || a == "--buckets" => json!({ "buckets": true }),
        ("stats", Some(a)) => return Err(RequestLineError::StatsArgument(a.to_string())),
        (_, Some(a)) => {
            return Err(RequestLineError::NoArgument {
                request: request.to_string(),
                arg: a.to_string(),
            });
        }
        (_, None) => json!({}),
    };
    Ok(json!({"id": id, "req": request, "args": args}).to_string())
}

/// One request, one reply line (with its newline).
pub fn request(path: &Path, line: &str, timeout: Duration) -> std::io::Result<String> {
    let mut s = std::os::unix::net::UnixStream::connect(path)?;
    exchange(&mut s, line, timeout)
}

/// Write the line, read one reply line. A daemon that refused the connection at accept
/// (`too_many_connections`) wrote its reply and closed: the write may then fail (a broken
/// pipe), and the reply waiting to be read is the answer all the same.
fn exchange(
    s: &mut std::os::unix::net::UnixStream,
    line: &str,
    timeout: Duration,
) -> std::io::Result<String> {
    use std::io::{BufRead, Write};
    s.set_read_timeout(Some(timeout))?;
    let written = s
        .write_all(line.as_bytes())
        .and_then(|()| s.write_all(b"\n"));
    let mut reply = String::new();
    let read = std::io::BufReader::new(&*s).read_line(&mut reply);
    match (written, read) {
        (_, Ok(_)) if !reply.is_empty() => Ok(reply),
        (Err(e), _) => Err(e),
        (Ok(()), r) => r.map(|_| reply),
    }
}

/// Why a connection to a daemon failed, for a person: what is wrong with the daemon of
/// `instance`, not the socket's errno.
pub fn connect_failure(instance: &str, path: &Path, e: &std::io::Error) -> String {
    use std::io::ErrorKind as K;
    let p = path.display();
    match e.kind() {
        K::NotFound => format!(
            "no daemon of instance {instance:?}: nothing listens at {p} (start one with `controller launch --instance {instance}`)"
        ),
        K::ConnectionRefused | K::WouldBlock => format!(
            "no daemon answers on {p}: the socket is left from a daemon of instance {instance:?} that is not running (the next launch of the instance removes it)"
        ),
        K::PermissionDenied => format!(
            "cannot reach {p}: permission denied (the daemon of instance {instance:?} runs as another user?)"
        ),
        _ => format!("cannot connect to {p}: {e}"),
    }
}

/// [`request`] for a person (`controller ctl`): the failure as a sentence that says what is
/// wrong with the daemon of `instance`, not the socket's errno.
pub fn request_for_person(
    instance: &str,
    path: &Path,
    line: &str,
    timeout: Duration,
) -> Result<String, String> {
    use std::io::ErrorKind as K;
    let p = path.display();
    let mut s = std::os::unix::net::UnixStream::connect(path)
        .map_err(|e| connect_failure(instance, path, &e))?;
    match exchange(&mut s, line, timeout) {
        Ok(r) if r.is_empty() => Err(format!(
            "the daemon of instance {instance:?} closed the connection without a reply (it is stopping?)"
        )),
        Ok(r) => Ok(r),
        Err(e) if matches!(e.kind(), K::WouldBlock | K::TimedOut) => Err(format!(
            "the daemon of instance {instance:?} did not answer within {timeout:?}"
        )),
        Err(e) => Err(format!("the exchange with {p} failed: {e}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn request_lines_carry_the_argument_under_its_name() {
        let v = |r, a| -> serde_json::Value {
            serde_json::from_str(&request_line(7, r, a).unwrap()).unwrap()
        };
        assert_eq!(
            v("set-period", Some("60ms")),
            serde_json::json!({"id": 7, "req": "set-period", "args": {"period": "60ms"}})
        );
        assert_eq!(v("record", Some("stop"))["args"]["action"], "stop");
        assert_eq!(v("stats", Some("buckets"))["args"]["buckets"], true);
        assert_eq!(v("status", None)["args"], serde_json::json!({}));
        assert_eq!(
            request_line(1, "arm", Some("now")),
            Err(RequestLineError::NoArgument {
                request: "arm".into(),
                arg: "now".into()
            })
        );
        assert!(matches!(
            request_line(1, "stats", Some("all")),
            Err(RequestLineError::StatsArgument(_))
        ));
        assert!(matches!(
            request_line(1, "set-period", None),
            Err(RequestLineError::MissingArgument(_))
        ));
    }

    #[test]
    fn instances_are_the_valid_socket_names_of_a_directory() {
        let dir = std::env::temp_dir().join(format!("plane-instances-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        for f in ["b.sock", "a-1.sock", "bad name.sock", "c.txt", ".sock"] {
            std::fs::write(dir.join(f), "").unwrap();
        }
        assert_eq!(instances_in(&dir), vec!["a-1".to_string(), "b".to_string()]);
        assert!(instances_in(&dir.join("absent")).is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_missing_socket_is_named_with_the_instance() {
        let path = Path::new("/nonexistent/robotctl/x.sock");
        let e = request_for_person("x", path, "{}", Duration::from_secs(1)).unwrap_err();
        assert!(e.contains("no daemon of instance \"x\""), "{e}");
    }
}
