//! Real-time set-up of a process or thread, each step optional and reported as applied or not
//! with the reason (typically a missing permission): `mlockall` (no page faults later),
//! SCHED_FIFO with a priority (`thread-priority`), pinning to a CPU (`core_affinity`).
//! Done once before the first tick, never inside it.
//!
//! The other side of it: the threads of a process that are not its real-time loop (the
//! controller's control plane and supervision, its telemetry collector) put themselves below
//! both loops with [`lower_this_thread`]: `SCHED_OTHER` at nice [`NON_RT_NICE`].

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

/// Log what `apply` did for `whose` (the loop, the plant): each requested step applied at INFO,
/// each one refused at WARN with why (the run goes on without it: its summary's `rt_setup` says
/// so too), or at ERROR where the request requires every step (`require`: the caller stops,
/// [`required`]).
pub fn log(items: &[RtItem], whose: &str, req: &RtRequest) {
    for i in items.iter().filter(|i| i.requested) {
        if i.applied {
            tracing::info!(
                "{whose}'s real-time set-up: {} applied ({})",
                i.what,
                i.detail
            );
        } else if req.require {
            tracing::error!(
                "{whose}'s real-time set-up: {} refused ({}); --require-rt: it does not run",
                i.what,
                i.detail
            );
        } else {
            tracing::warn!(
                "{whose}'s real-time set-up: {} refused ({}); it runs without it (--require-rt makes this fatal)",
                i.what,
                i.detail
            );
        }
    }
}

/// The steps asked for and refused, `what (why)` each, joined by `; ` (`None`: every step
/// asked for was applied).
pub fn refused(items: &[RtItem]) -> Option<String> {
    let r: Vec<String> = items
        .iter()
        .filter(|i| i.requested && !i.applied)
        .map(|i| format!("{} ({})", i.what, i.detail))
        .collect();
    (!r.is_empty()).then(|| r.join("; "))
}

/// `Err` with the refused steps where `req` requires every step and one was refused.
pub fn required(items: &[RtItem], req: &RtRequest) -> Result<(), String> {
    match refused(items) {
        Some(r) if req.require => Err(r),
        _ => Ok(()),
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

/// The nice value of the non-real-time threads ([`lower_this_thread`]).
///
/// `SCHED_OTHER` at nice 10, not `SCHED_IDLE` nor `SCHED_BATCH`: below a loop at `SCHED_FIFO`
/// whatever its nice (any real-time thread preempts any normal one), and below a loop left at
/// `SCHED_OTHER` nice 0 (no real-time permission) by CFS weights of 1024 to 110, about 9 to 1
/// when both want the CPU; yet not starved on a busy machine as `SCHED_IDLE` (weight 3) would
/// be, where `ctl`, the soak's polls and the collector's draining of the ring must still get
/// through. `SCHED_BATCH` changes only wake-up preemption, which the nice value already settles.
pub const NON_RT_NICE: i32 = 10;

/// Put the calling thread at `SCHED_OTHER`, nice [`NON_RT_NICE`] (set from the thread itself:
/// a thread inherits its creator's policy and nice, so one made by a loop at `SCHED_FIFO` would
/// otherwise run at the loop's priority). `what` names the thread for the log. A failure is
/// logged once per process (a warning), never fatal: the thread runs on where it was.
pub fn lower_this_thread(what: &str) -> Result<(), String> {
    static TOLD: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
    crate::sys::set_this_thread_normal(NON_RT_NICE).map_err(|e| {
        let why = format!(
            "cannot put the {what} thread at SCHED_OTHER nice {NON_RT_NICE}: {e}; it keeps its inherited priority"
        );
        if !TOLD.swap(true, std::sync::atomic::Ordering::Relaxed) {
            tracing::warn!("{why}");
        }
        why
    })
}

/// The calling thread's scheduling: its policy (`SCHED_OTHER` = 0, `SCHED_FIFO` = 1) and nice.
pub fn this_thread_scheduling() -> Result<(i32, i32), String> {
    crate::sys::this_thread_scheduling().map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A thread made by a thread at SCHED_FIFO (where permitted) inherits it; lowering itself
    /// puts it at SCHED_OTHER nice 10, and its creator keeps its own scheduling.
    #[test]
    fn a_thread_lowers_itself_below_a_real_time_creator() {
        let (creator, child) = std::thread::spawn(|| {
            let rt = apply(&RtRequest {
                priority: Some(10),
                ..Default::default()
            });
            let child = std::thread::spawn(|| {
                let inherited = this_thread_scheduling().unwrap();
                lower_this_thread("test").unwrap();
                (inherited, this_thread_scheduling().unwrap())
            })
            .join()
            .unwrap();
            ((rt[1].applied, this_thread_scheduling().unwrap()), child)
        })
        .join()
        .unwrap();
        let ((fifo, creator_now), (inherited, lowered)) = (creator, child);
        assert_eq!(lowered, (0, NON_RT_NICE), "SCHED_OTHER, nice 10");
        if fifo {
            assert_eq!(inherited.0, 1, "inherited SCHED_FIFO");
            assert_eq!(creator_now.0, 1, "the creator is still at SCHED_FIFO");
        } else {
            assert_eq!(inherited, creator_now);
        }
    }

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
                require: false,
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
        // Refused: named; fatal only where every step is required.
        let why = refused(&bad).unwrap();
        assert!(why.starts_with("cpu_affinity (no CPU 100000"), "{why}");
        let mut req = RtRequest {
            cpu: Some(100_000),
            ..Default::default()
        };
        assert_eq!(required(&bad, &req), Ok(()));
        req.require = true;
        assert_eq!(required(&bad, &req), Err(why));
        assert_eq!(refused(&apply(&RtRequest::default())), None);
        assert_eq!(required(&apply(&RtRequest::default()), &req), Ok(()));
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
