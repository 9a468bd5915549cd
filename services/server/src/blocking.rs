//! CPU-heavy work off the async runtime's threads.
//!
//! Contract: [`cpu`] runs `work` on tokio's blocking pool and returns its result. A panic in it
//! becomes INTERNAL naming `what`, with the payload in the operator log only (no panic text
//! reaches a client). The runtime threads stay free for Stop, Heartbeat and every other call
//! while a plan, an IK solve, a calibration fit or a preview is computed.
//!
//! At most one such job per core runs at once ([`cpu_slots`]); the others wait, asleep, for a
//! slot. Without that, 128 CPU-heavy calls on 2 cores made 128 runnable threads, and the
//! runtime's 2 got 2/130 of the machine: a Stop took 1.8 s to answer. A slot is held until the
//! job ends, even when its caller went away, so abandoned work cannot oversubscribe the cores.

use std::sync::{Arc, OnceLock};

use tokio::sync::Semaphore;

use crate::error::ServiceError;

/// The CPU-heavy jobs that may run at once: one per core.
pub(crate) fn cpu_slots() -> &'static Arc<Semaphore> {
    static SLOTS: OnceLock<Arc<Semaphore>> = OnceLock::new();
    SLOTS.get_or_init(|| {
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        Arc::new(Semaphore::new(cores))
    })
}

/// Runs `work` (named `what` for errors) on the blocking pool.
pub(crate) async fn cpu<T, F>(what: &'static str, work: F) -> Result<T, ServiceError>
where
    T: Send + 'static,
    F: FnOnce() -> T + Send + 'static,
{
    let slot = cpu_slots()
        .clone()
        .acquire_owned()
        .await
        .map_err(|_| ServiceError::Internal(format!("the {what} task could not start")))?;
    tokio::task::spawn_blocking(move || {
        let _slot = slot;
        work()
    })
    .await
    .map_err(|e| {
        tracing::error!("{what} task failed: {e}");
        ServiceError::Internal(format!("the {what} task failed"))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_result_comes_back_and_a_panic_is_internal_without_its_payload() {
        assert_eq!(cpu("sum", || 2 + 2).await.unwrap(), 4);
        let e = cpu("fit", || -> u32 { panic!("secret /etc/path") })
            .await
            .unwrap_err();
        let text = e.to_string();
        assert!(text.contains("the fit task failed"), "{text}");
        assert!(!text.contains("secret"), "{text}");
    }
}
