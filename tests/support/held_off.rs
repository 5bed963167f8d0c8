//! Real-time end-to-end tests on a VM that stalls: a scenario whose
//! unexpected fault the daemon reports with a hold-off of its loop
//! (`status.fault.loop_held_off`, the host stalled within 1 s before the
//! fault) is repeated, and says so; any other failure fails the test.

#![allow(dead_code)]

use std::sync::Mutex;

use serde_json::Value;

/// The latest fault with a hold-off that the running attempt saw.
static HELD_OFF_FAULT: Mutex<Option<String>> = Mutex::new(None);

/// Notes `status` if it shows a fault the daemon reports with a hold-off.
pub fn note_status(status: &Value) {
    if status["state"] == "fault" && !status["fault"]["loop_held_off"].is_null() {
        *HELD_OFF_FAULT.lock().unwrap() = Some(status["fault"].to_string());
    }
}

/// The fault with a hold-off noted since the last call, if any.
pub fn take_noted() -> Option<String> {
    HELD_OFF_FAULT.lock().unwrap().take()
}

/// Runs `attempt` up to `attempts` times: a failing attempt is repeated
/// only when it saw a fault with a hold-off of the loop.
pub fn repeat_after_hold_offs(name: &str, attempts: usize, attempt: impl Fn()) {
    for n in 1..=attempts {
        take_noted();
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(&attempt)) {
            Ok(()) => return,
            Err(panic) => match take_noted() {
                Some(fault) if n < attempts => {
                    eprintln!("{name}: attempt {n} failed after a hold-off of the loop: {fault}; repeating");
                }
                _ => std::panic::resume_unwind(panic),
            },
        }
    }
}

/// [`repeat_after_hold_offs`] for an async attempt: each attempt on a
/// fresh two-worker tokio runtime.
pub fn block_on_repeating<F: std::future::Future<Output = ()>>(
    name: &str,
    attempts: usize,
    attempt: impl Fn() -> F,
) {
    repeat_after_hold_offs(name, attempts, || {
        tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .unwrap()
            .block_on(attempt())
    });
}
