//! What an instance's iceoryx2 domain leaves on the machine, and how it is removed: the
//! [`DomainGuard`] every process (but a spawned plant) and test holds while it uses an instance, the
//! sweep of an instance's files, the refusal of another user's files, and the live nodes (with
//! their pids) that the error sentences name.
//!
//! # What iceoryx2 0.10 leaves where
//!
//! Per domain (every name starts with the domain's prefix `rctl_<instance>_`, see
//! [`crate::config`]):
//! - `/dev/shm/rctl_<instance>_<hash>_node.0_10_0.global_mgmt`: the domain's global management
//!   segment (node ids), made with the first node and never removed by iceoryx2;
//! - `/dev/shm/rctl_<instance>_*.{data,dynamic,connection,event_mgmt}`: the services' dynamic
//!   state, the ports' data segments and the zero-copy connections (removed with the last port,
//!   service and node that use them, unless the process dies first);
//! - `/tmp/iceoryx2/services/rctl_<instance>_<hash>.service`: a service's static config (a
//!   service whose maker died while making it is left there half made: `HangsInCreation`);
//! - `/tmp/iceoryx2/rctl_<instance>_<id>.event`: an event's listener socket;
//! - `/tmp/iceoryx2/nodes/rctl_<instance>_<node id>.node_monitor{,_context,_owner_lock}`: a
//!   node's liveness (the owner lock is held by its process), and
//!   `/tmp/iceoryx2/nodes/<node id>/rctl_<instance>_*` (`node.details`, `.service_tag`): what the
//!   node is and which services it uses, in a directory named by the node id alone.
//!
//! Global, shared by every iceoryx2 domain and user of the machine (never removed here): the
//! directories `/tmp/iceoryx2`, `/tmp/iceoryx2/nodes`, `/tmp/iceoryx2/services`. The default
//! domain (prefix `iox2_`, `/dev/shm/iox2_*_global_mgmt`) is not the project's: nothing of the
//! project uses it (the raw iceoryx2 measurement has a domain of its own, `rawlat-<pid>-<n>`).

use crate::error::{BusError, Classify, DomainError, ForeignFile, LiveNode, Scene, sentence};
use crate::svc::PairService as Svc;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// Check an instance name: it becomes part of service and node names.
pub fn check_instance(instance: &str) -> Result<(), BusError> {
    if settings::instance_name_ok(instance) {
        Ok(())
    } else {
        Err(BusError::InvalidInstance(instance.to_string()))
    }
}

/// The iceoryx2 config of an instance: its own domain, every file it makes (in `/dev/shm` and
/// under iceoryx2's root folder) prefixed `rctl_<instance>_`, so that one pair's resources never
/// mix with another's, can be counted, and are all gone after a clean shutdown.
pub fn config(instance: &str) -> Result<Config, BusError> {
    check_instance(instance)?;
    let mut c = Config::default();
    let prefix = domain_prefix(instance);
    c.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|error| DomainError { prefix, error })?;
    Ok(c)
}

/// The prefix of every file of an instance's iceoryx2 domain.
pub fn domain_prefix(instance: &str) -> String {
    format!("rctl_{instance}_")
}

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// iceoryx2's root folder (its default config's, which the instances' configs keep).
pub fn root_dir() -> PathBuf {
    PathBuf::from(Config::default().global.root_path().to_string())
}

/// The live nodes of the instance's domain, its dead nodes' resources removed first (every
/// dead node of the domain: the domain is the instance's alone). A node without readable
/// details is listed with pid 0.
pub fn live_nodes(instance: &str) -> Vec<LiveNode> {
    let mut nodes = Vec::new();
    let Ok(cfg) = config(instance) else {
        return nodes;
    };
    let _ = Node::<Svc>::list(&cfg, |state| {
        match state {
            NodeState::Dead(view) => {
                let _ = view.try_remove_stale_resources();
            }
            NodeState::Alive(view) => nodes.push(match view.details() {
                Some(d) => LiveNode {
                    name: d.name().as_str().to_string(),
                    pid: u32::try_from(d.process_id().value()).unwrap_or(0),
                },
                None => LiveNode {
                    name: "(unnamed)".into(),
                    pid: 0,
                },
            }),
            _ => {}
        }
        CallbackProgression::Continue
    });
    nodes
}

/// The live nodes of the instance in other processes than this one.
pub fn other_processes(instance: &str) -> Vec<LiveNode> {
    let me = std::process::id();
    live_nodes(instance)
        .into_iter()
        .filter(|n| n.pid != me)
        .collect()
}

/// A file (or node directory) of an instance's domain, with its owner.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DomainFile {
    pub path: PathBuf,
    pub uid: u32,
    /// A node directory (`/tmp/iceoryx2/nodes/<node id>`) that holds files of the domain.
    pub dir: bool,
}

/// Every file of the instance's domain in `/dev/shm` and under iceoryx2's root folder (the
/// node directories that hold one listed after their files). Not for the real-time loop.
pub fn domain_files(instance: &str) -> Vec<DomainFile> {
    let prefix = domain_prefix(instance);
    let root = root_dir();
    let mut found = Vec::new();
    for dir in [
        PathBuf::from(SHM_DIR),
        root.clone(),
        root.join("services"),
        root.join("nodes"),
    ] {
        files_in(&dir, &prefix, &mut found);
    }
    if let Ok(rd) = std::fs::read_dir(root.join("nodes")) {
        for e in rd.flatten() {
            if !e.file_type().is_ok_and(|t| t.is_dir()) {
                continue;
            }
            let before = found.len();
            files_in(&e.path(), &prefix, &mut found);
            if found.len() > before
                && let Ok(m) = std::fs::symlink_metadata(e.path())
            {
                found.push(DomainFile {
                    path: e.path(),
                    uid: m.uid(),
                    dir: true,
                });
            }
        }
    }
    found
}

fn files_in(dir: &Path, prefix: &str, found: &mut Vec<DomainFile>) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    for e in rd.flatten() {
        if !e.file_name().to_string_lossy().starts_with(prefix) {
            continue;
        }
        if let Ok(m) = std::fs::symlink_metadata(e.path())
            && !m.is_dir()
        {
            found.push(DomainFile {
                path: e.path(),
                uid: m.uid(),
                dir: false,
            });
        }
    }
}

/// This process's effective uid.
pub fn my_uid() -> u32 {
    nix::unistd::geteuid().as_raw()
}

/// Refuse the instance when a file of its domain belongs to another user (planted, or left by
/// another user's pair): iceoryx2 would fail on it with an error that names no file
/// (`UnableToGenerateUniqueNodeId`, `InsufficientPermissions`, `InternalError`), and it is not
/// ours to remove. Called before a node is made.
pub fn check_owner(instance: &str) -> Result<(), BusError> {
    check_instance(instance)?;
    let me = my_uid();
    match domain_files(instance).into_iter().find(|f| f.uid != me) {
        None => Ok(()),
        Some(f) => Err(BusError::ForeignFile(Box::new(ForeignFile {
            instance: instance.to_string(),
            path: f.path,
            uid: f.uid,
            ours: me,
        }))),
    }
}

/// Remove every file of the instance's domain that belongs to this user (another user's are
/// left, and refused by [`check_owner`]), and the node directories left empty. Only when no
/// process but this one has a live node of the instance: returns the number of entries
/// removed, or the other processes' nodes (nothing removed). Not for the real-time loop.
///
/// Sound because iceoryx2 knows a node as alive by a file lock its process holds: with no
/// other process's node alive, nothing else uses the domain (a process that is making its
/// first node of the instance at this very instant may lose it and fail; the instances are
/// the pair's and the tests' own).
pub fn sweep(instance: &str) -> Result<usize, Vec<LiveNode>> {
    if check_instance(instance).is_err() {
        return Ok(0);
    }
    let others = other_processes(instance);
    if !others.is_empty() {
        return Err(others);
    }
    // The global management segment too: a file of the prefix like the others (iceoryx2's
    // `testing::remove_global_mgmt_segment` would remove it whoever it belongs to).
    let mut removed = 0;
    let me = my_uid();
    for f in domain_files(instance) {
        if f.uid != me {
            continue;
        }
        let gone = if f.dir {
            // Only a directory the domain's files were all of: another domain's stays.
            std::fs::remove_dir(&f.path).is_ok()
        } else {
            std::fs::remove_file(&f.path).is_ok()
        };
        removed += usize::from(gone);
    }
    Ok(removed)
}

/// Before a launch makes anything of the instance: refuse another user's files, and remove
/// what a process of the instance that is gone left behind (a service half made by a daemon
/// killed while making it, which iceoryx2's dead-node clean-up does not remove and which every
/// later opener would see as `HangsInCreation`), when no process has a live node of it.
/// Returns the number of entries removed.
pub fn recover(instance: &str) -> Result<usize, BusError> {
    check_owner(instance)?;
    let n = sweep(instance).unwrap_or(0);
    if n > 0 {
        tracing::info!(
            instance,
            removed = n,
            "removed what earlier processes of the instance left in /dev/shm and /tmp/iceoryx2"
        );
    }
    Ok(n)
}

/// The machine's state a sentence names ([`crate::error::sentence`]).
pub fn scene(instance: &str) -> Scene {
    let ours = my_uid();
    let root = root_dir();
    let foreign_root = std::fs::metadata(&root).ok().and_then(|m| {
        // Another user's folder that this one cannot enter and write into.
        let usable = nix::unistd::access(
            &root,
            nix::unistd::AccessFlags::W_OK | nix::unistd::AccessFlags::X_OK,
        )
        .is_ok();
        (m.uid() != ours && !usable)
            .then(|| (root.display().to_string(), m.uid(), m.mode() & 0o7777))
    });
    Scene {
        others: other_processes(instance),
        foreign_root,
        ours,
        files: domain_files(instance).len(),
    }
}

/// The sentence of an iceoryx2 set-up error of `instance`, or nothing when it means nothing
/// a user can act on. Looks at the machine (on error only).
pub fn hint<E: Classify>(error: &E, instance: &str) -> String {
    match error.trouble() {
        Some(t) => sentence(t, instance, &scene(instance)),
        None => String::new(),
    }
}

/// Held while a process (a binary, a bench, a test) uses an instance: when dropped, also
/// during a panic's unwinding, it removes every file of the instance's domain if this process
/// is the last one with a node of it ([`sweep`]), and otherwise leaves them to the last one.
///
/// Drop it after this process's nodes of the instance are gone or will not be used again
/// (declare it before them, so it is dropped after them): a node of this process still held
/// by another thread (a bench's responder when the main thread panics) loses its files.
#[derive(Debug)]
#[must_use = "the domain is released when the guard is dropped"]
pub struct DomainGuard {
    instance: String,
}

impl DomainGuard {
    /// A guard of `instance` (its name checked).
    pub fn new(instance: &str) -> Result<Self, BusError> {
        check_instance(instance)?;
        Ok(Self {
            instance: instance.to_string(),
        })
    }

    pub fn instance(&self) -> &str {
        &self.instance
    }
}

impl Drop for DomainGuard {
    fn drop(&mut self) {
        match sweep(&self.instance) {
            Ok(n) => tracing::debug!(instance = %self.instance, removed = n, "domain released"),
            Err(others) => {
                tracing::debug!(instance = %self.instance, ?others, "domain left to its other processes")
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unique(name: &str) -> String {
        static N: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        format!(
            "{name}-{}-{}",
            std::process::id(),
            N.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        )
    }

    #[test]
    fn a_guard_removes_the_domain_after_its_ports_and_during_a_panic() {
        let instance = unique("domain-guard");
        {
            let _guard = DomainGuard::new(&instance).unwrap();
            let node = crate::node(&instance, "plant").unwrap();
            let s = crate::sample_service(&node, &instance).unwrap();
            let _p = s.publisher_builder().create().unwrap();
            let _e = crate::event_service(&node, &instance, msgs::TOPIC_COMMAND_EVENT).unwrap();
            assert!(!domain_files(&instance).is_empty());
            assert_eq!(live_nodes(&instance).len(), 1);
            assert!(other_processes(&instance).is_empty());
        }
        assert_eq!(domain_files(&instance), Vec::new());

        // A thread that panics with its ports open: the guard is dropped while unwinding.
        let i2 = instance.clone();
        let panicked = std::thread::spawn(move || {
            let _guard = DomainGuard::new(&i2).unwrap();
            let node = crate::node(&i2, "plant").unwrap();
            let s = crate::command_service(&node, &i2).unwrap();
            let _sub = s.subscriber_builder().create().unwrap();
            assert!(!domain_files(&i2).is_empty());
            // A node of this process that is never dropped (a leaked thread's).
            std::mem::forget(crate::node(&i2, "controller").unwrap());
            panic!("midway");
        })
        .join();
        assert!(panicked.is_err());
        assert_eq!(domain_files(&instance), Vec::new());
    }

    #[test]
    fn a_bad_instance_has_no_guard_and_no_files() {
        assert!(DomainGuard::new("a/b").is_err());
        assert!(check_owner("a b").is_err());
        assert_eq!(sweep("a/b"), Ok(0));
    }
}
