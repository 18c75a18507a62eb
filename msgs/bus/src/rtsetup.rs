//! Real-time set-up of a process or thread, each step optional and reported as applied or not
//! with the reason (typically a missing permission): `mlockall` (no page faults later),
//! SCHED_FIFO with a priority (`thread-priority`), pinning to a CPU (`core_affinity`).
//! Done once before the first tick, never inside it.

use serde::{Deserialize, Serialize};

pub use settings::RtRequest;

/// One step of the set-up and what became of it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RtItem {
    pub what: String,
    pub requested: bool,
    pub applied: bool,
    pub detail: String,
}

fn item(what: &str, requested: bool, result: Result<String, String>) -> RtItem {
    let (applied, detail) = match result {
        Ok(d) => (requested, d),
        Err(e) => (false, e),
    };
    RtItem {
        what: what.to_string(),
        requested,
        applied,
        detail,
    }
}

/// Apply `req` to the calling thread (mlockall to the whole process).
pub fn apply(req: &RtRequest) -> Vec<RtItem> {
    let mut out = Vec::with_capacity(3);
    out.push(if req.mlockall {
        use nix::sys::mman::{MlockAllFlags, mlockall};
        item(
            "mlockall",
            true,
            mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE)
                .map(|()| "current and future pages locked".to_string())
                .map_err(|e| {
                    format!(
                        "mlockall failed: {e} (needs CAP_IPC_LOCK or a large enough RLIMIT_MEMLOCK)"
                    )
                }),
        )
    } else {
        item("mlockall", false, Ok("not requested".into()))
    });
    out.push(match req.priority {
        Some(p) => {
            use thread_priority::{
                RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue,
                ThreadSchedulePolicy, set_thread_priority_and_policy, thread_native_id,
            };
            // With a real-time policy the cross-platform value is the POSIX priority itself.
            let r = ThreadPriorityValue::try_from(p)
                .map_err(|e| format!("{e:?}"))
                .and_then(|v| {
                    set_thread_priority_and_policy(
                        thread_native_id(),
                        ThreadPriority::Crossplatform(v),
                        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
                    )
                    .map_err(|e| format!("{e:?}"))
                });
            item(
                "sched_fifo",
                true,
                r.map(|()| format!("SCHED_FIFO priority {p}"))
                    .map_err(|e| format!("SCHED_FIFO priority {p} refused: {e} (needs CAP_SYS_NICE or an RLIMIT_RTPRIO)")),
            )
        }
        None => item("sched_fifo", false, Ok("not requested".into())),
    });
    out.push(match req.cpu {
        Some(cpu) => {
            let ids = core_affinity::get_core_ids().unwrap_or_default();
            let r = match ids.iter().find(|c| c.id == cpu) {
                None => Err(format!(
                    "no CPU {cpu} (this process may use {:?})",
                    ids.iter().map(|c| c.id).collect::<Vec<_>>()
                )),
                Some(c) if core_affinity::set_for_current(*c) => Ok(format!("pinned to CPU {cpu}")),
                Some(_) => Err(format!("pinning to CPU {cpu} failed")),
            };
            item("cpu_affinity", true, r)
        }
        None => item("cpu_affinity", false, Ok("not requested".into())),
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_requested_reports_three_items_not_applied() {
        let r = apply(&RtRequest::default());
        assert_eq!(r.len(), 3);
        assert!(
            r.iter()
                .all(|i| !i.requested && !i.applied && i.detail == "not requested")
        );
    }

    #[test]
    fn requests_are_applied_or_say_why_not() {
        // Run on a thread of its own so the test harness's threads keep their scheduling.
        let r = std::thread::spawn(|| {
            apply(&RtRequest {
                mlockall: false,
                priority: Some(10),
                cpu: Some(0),
            })
        })
        .join()
        .unwrap();
        // Applied, the detail says what was set; not applied, why.
        for (i, (done, why)) in r[1..].iter().zip([
            ("SCHED_FIFO priority 10", "refused"),
            ("pinned to CPU 0", "CPU 0"),
        ]) {
            assert!(i.requested);
            assert!(
                i.detail.contains(if i.applied { done } else { why }),
                "{i:?}"
            );
        }
        let bad = std::thread::spawn(|| {
            apply(&RtRequest {
                cpu: Some(100_000),
                ..Default::default()
            })
        })
        .join()
        .unwrap();
        assert!(
            !bad[2].applied && bad[2].detail.contains("no CPU 100000"),
            "{:?}",
            bad[2]
        );
        assert!(
            RtRequest {
                priority: Some(0),
                ..Default::default()
            }
            .validate("plant.rt")
            .is_err()
        );
    }
}
