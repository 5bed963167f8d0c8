//! Real-time setup of the loop thread: pin to a core, SCHED_FIFO at a
//! priority, lock memory. Each step that the system refuses is logged as a
//! warning and reported; the loop runs anyway.

use serde::Serialize;

/// What the loop thread asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtSettings {
    pub core: Option<usize>,
    /// SCHED_FIFO priority 1–99; `None` leaves the normal scheduler.
    pub priority: Option<u8>,
    pub mlockall: bool,
}

/// What the system granted.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct RtReport {
    pub pinned_core: Option<usize>,
    pub fifo_priority: Option<u8>,
    pub memory_locked: bool,
    /// One sentence per refused step.
    pub warnings: Vec<String>,
}

/// Applies `settings` to the calling thread (memory locking is process-wide).
pub fn apply(settings: &RtSettings) -> RtReport {
    let mut report = RtReport::default();
    if let Some(core) = settings.core {
        let known = core_affinity::get_core_ids().unwrap_or_default();
        match known.iter().find(|c| c.id == core) {
            Some(id) if core_affinity::set_for_current(*id) => report.pinned_core = Some(core),
            Some(_) => report
                .warnings
                .push(format!("could not pin the loop thread to core {core}")),
            None => report.warnings.push(format!(
                "core {core} is not available to this process (cores: {:?}); loop not pinned",
                known.iter().map(|c| c.id).collect::<Vec<_>>()
            )),
        }
    }
    if let Some(priority) = settings.priority {
        use thread_priority::unix::{
            set_thread_priority_and_policy, thread_native_id, RealtimeThreadSchedulePolicy,
            ScheduleParams, ThreadSchedulePolicy,
        };
        let prio = thread_priority::ThreadPriority::from_posix(ScheduleParams {
            sched_priority: i32::from(priority),
        });
        match set_thread_priority_and_policy(
            thread_native_id(),
            prio,
            ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
        ) {
            Ok(()) => report.fifo_priority = Some(priority),
            Err(e) => report.warnings.push(format!(
                "SCHED_FIFO priority {priority} refused ({e:?}); the loop runs at normal priority (grant CAP_SYS_NICE or LimitRTPRIO)"
            )),
        }
    }
    if settings.mlockall {
        // SAFETY: mlockall has no memory-safety preconditions.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc == 0 {
            report.memory_locked = true;
        } else {
            report.warnings.push(format!(
                "mlockall refused ({}); page faults may delay the loop (grant CAP_IPC_LOCK or LimitMEMLOCK)",
                std::io::Error::last_os_error()
            ));
        }
    }
    for w in &report.warnings {
        tracing::warn!("{w}");
    }
    report
}
