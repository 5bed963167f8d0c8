//! Real-time plumbing of the control loop: the loop thread's setup (core,
//! SCHED_FIFO, mlockall), its pacing (absolute deadlines or lockstep), the
//! runner that drives a pluggable `Cycle`, and allocation-free timing
//! statistics. State crosses to the rest of the daemon only through
//! lock-free structures: a triple buffer (snapshot) and SPSC rings
//! (commands in, telemetry out).

pub mod pacer;
pub mod runner;
pub mod stats;
pub mod thread;

pub use pacer::{monotonic_now, LockstepClock, LockstepPacer, LoopStall, MonotonicPacer, Pacer};
pub use runner::{
    Cycle, CycleContext, LoopConfig, LoopEnds, LoopRunner, LoopShared, LoopSnapshot, LoopThread,
    StepOutcome, LOCKSTEP_IDLE_POLL,
};
pub use stats::{Histogram, Percentiles, TimingStats, TimingSummary};
pub use thread::{RtReport, RtSettings};
