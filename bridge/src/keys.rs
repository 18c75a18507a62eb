//! The Zenoh key expressions of the fleet: `robotctl/<host>/<instance>/<what>`.
//!
//! | key | kind | payload |
//! | --- | --- | --- |
//! | `robotctl/<host>/<instance>/status` | publication (on a change, else every second) and queryable (the latest) | [`crate::status`]'s JSON |
//! | `robotctl/<host>/<instance>/telemetry` | publication, decimated per topic | a line of the daemon's `subscribe` stream |
//! | `robotctl/<host>/<instance>/events` | publication, every event | a `/events` line of the same stream |
//! | `robotctl/<host>/<instance>/ctl` | queryable | the control plane's request line in, its reply line out |
//! | `robotctl/<host>/<instance>/alive` | liveliness token | while the bridge serves the pair |
//!
//! `<host>` is the bridge's `--host` (default: the host name) and `<instance>` the daemon's
//! instance; both are single key chunks (instance names are letters, digits, `-` and `_`; a host
//! name's other characters are replaced by `_`).

use std::fmt;

/// The first chunk of every key.
pub const ROOT: &str = "robotctl";

/// What a key of a pair names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Leaf {
    Status,
    Telemetry,
    Events,
    Ctl,
    Alive,
}

impl Leaf {
    pub fn as_str(self) -> &'static str {
        match self {
            Leaf::Status => "status",
            Leaf::Telemetry => "telemetry",
            Leaf::Events => "events",
            Leaf::Ctl => "ctl",
            Leaf::Alive => "alive",
        }
    }
}

/// A pair on the network: its host's chunk and its instance.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct PairName {
    pub host: String,
    pub instance: String,
}

impl fmt::Display for PairName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.host, self.instance)
    }
}

/// Why a `HOST/INSTANCE` or a host name cannot name a pair.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    #[error(
        "{0:?} is not HOST/INSTANCE (e.g. `lab-1/pair-a`: the host as the bridge publishes it, see `robotctl-bridge fleet`)"
    )]
    NotHostSlashInstance(String),
    #[error("host {0:?}: a host is 1-64 characters without '/', '*', '$', '?', '#' or spaces")]
    Host(String),
    #[error("instance {0:?}: use 1-64 characters of letters, digits, '-' and '_'")]
    Instance(String),
}

/// A host name as one key chunk: every character a key expression reserves (`/ * $ ? #`),
/// whitespace and control characters replaced by `_`.
pub fn host_chunk(name: &str) -> Result<String, KeyError> {
    let chunk: String = name
        .chars()
        .map(|c| {
            if matches!(c, '/' | '*' | '$' | '?' | '#') || c.is_whitespace() || c.is_control() {
                '_'
            } else {
                c
            }
        })
        .collect();
    if chunk.is_empty() || chunk.len() > 64 || chunk.starts_with('@') {
        return Err(KeyError::Host(name.to_string()));
    }
    Ok(chunk)
}

/// This machine's host name as a key chunk.
pub fn this_host() -> Result<String, KeyError> {
    let name = nix::unistd::gethostname()
        .ok()
        .and_then(|h| h.into_string().ok())
        .unwrap_or_default();
    host_chunk(&name)
}

impl PairName {
    pub fn new(host: &str, instance: &str) -> Result<Self, KeyError> {
        if host_chunk(host)? != host {
            return Err(KeyError::Host(host.to_string()));
        }
        if !settings::instance_name_ok(instance) {
            return Err(KeyError::Instance(instance.to_string()));
        }
        Ok(Self {
            host: host.to_string(),
            instance: instance.to_string(),
        })
    }

    /// `HOST/INSTANCE` as a person writes it.
    pub fn parse(text: &str) -> Result<Self, KeyError> {
        match text.split_once('/') {
            Some((host, instance)) if !host.is_empty() && !instance.contains('/') => {
                Self::new(host, instance)
            }
            _ => Err(KeyError::NotHostSlashInstance(text.to_string())),
        }
    }

    /// The key of one of the pair's leaves.
    pub fn key(&self, leaf: Leaf) -> String {
        format!("{ROOT}/{}/{}/{}", self.host, self.instance, leaf.as_str())
    }

    /// The pair a concrete key of `leaf` names (`robotctl/h/i/status` -> h/i).
    pub fn of_key(key: &str, leaf: Leaf) -> Option<Self> {
        let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
        let mut parts = rest.split('/');
        let (host, instance, last) = (parts.next()?, parts.next()?, parts.next()?);
        if parts.next().is_some() || last != leaf.as_str() {
            return None;
        }
        Self::new(host, instance).ok()
    }
}

/// The key of `leaf` for every pair of `host`: `robotctl/<host>/*/<leaf>`.
pub fn host_wildcard(host: &str, leaf: Leaf) -> String {
    format!("{ROOT}/{host}/*/{}", leaf.as_str())
}

/// The key of `leaf` for every pair on the network: `robotctl/*/*/<leaf>`.
pub fn fleet_wildcard(leaf: Leaf) -> String {
    format!("{ROOT}/*/*/{}", leaf.as_str())
}

/// Whether `name` matches a `--instances` pattern: `*` any run of characters, `?` one, anything
/// else itself.
pub fn matches_pattern(pattern: &str, name: &str) -> bool {
    let (p, n): (Vec<char>, Vec<char>) = (pattern.chars().collect(), name.chars().collect());
    // The classic two-pointer wildcard match with backtracking to the last `*`.
    let (mut i, mut j) = (0, 0);
    let mut star: Option<(usize, usize)> = None;
    while j < n.len() {
        if i < p.len() && (p[i] == '?' || p[i] == n[j]) {
            i += 1;
            j += 1;
        } else if i < p.len() && p[i] == '*' {
            star = Some((i, j));
            i += 1;
        } else if let Some((si, sj)) = star {
            i = si + 1;
            j = sj + 1;
            star = Some((si, sj + 1));
        } else {
            return false;
        }
    }
    p[i..].iter().all(|&c| c == '*')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pair_names_its_keys_and_is_read_back_from_them() {
        let p = PairName::parse("lab-1/pair_a").unwrap();
        assert_eq!(p.key(Leaf::Status), "robotctl/lab-1/pair_a/status");
        assert_eq!(p.key(Leaf::Ctl), "robotctl/lab-1/pair_a/ctl");
        assert_eq!(
            PairName::of_key("robotctl/lab-1/pair_a/status", Leaf::Status),
            Some(p.clone())
        );
        assert_eq!(
            PairName::of_key("robotctl/lab-1/pair_a/ctl", Leaf::Status),
            None
        );
        assert_eq!(
            PairName::of_key("robotctl/lab-1/pair_a/status/x", Leaf::Status),
            None
        );
        assert_eq!(PairName::of_key("other/lab-1/a/status", Leaf::Status), None);
        assert_eq!(host_wildcard("h", Leaf::Ctl), "robotctl/h/*/ctl");
        assert_eq!(fleet_wildcard(Leaf::Alive), "robotctl/*/*/alive");
    }

    #[test]
    fn bad_names_are_refused_with_what_is_wrong() {
        assert!(matches!(
            PairName::parse("pair-a"),
            Err(KeyError::NotHostSlashInstance(_))
        ));
        assert!(matches!(
            PairName::parse("h/a/b"),
            Err(KeyError::NotHostSlashInstance(_))
        ));
        assert!(matches!(
            PairName::parse("/a"),
            Err(KeyError::NotHostSlashInstance(_))
        ));
        assert!(matches!(
            PairName::parse("h/a b"),
            Err(KeyError::Instance(_))
        ));
        assert!(matches!(PairName::parse("h*/a"), Err(KeyError::Host(_))));
        assert_eq!(host_chunk("my host/x").unwrap(), "my_host_x");
        assert_eq!(host_chunk("a*b$c?d#e").unwrap(), "a_b_c_d_e");
        assert!(host_chunk("").is_err());
        assert!(host_chunk("@admin").is_err());
    }

    #[test]
    fn instance_patterns_match_as_globs() {
        for (p, n, want) in [
            ("*", "anything", true),
            ("pair-*", "pair-a", true),
            ("pair-*", "pair-", true),
            ("pair-*", "other", false),
            ("p?ir", "pair", true),
            ("p?ir", "pir", false),
            ("*-a", "x-y-a", true),
            ("*-a", "x-y-b", false),
            ("a*b*c", "aXXbYYc", true),
            ("a*b*c", "aXXbYY", false),
            ("exact", "exact", true),
            ("exact", "exactly", false),
            ("", "", true),
            ("", "x", false),
        ] {
            assert_eq!(matches_pattern(p, n), want, "{p} vs {n}");
        }
    }
}
