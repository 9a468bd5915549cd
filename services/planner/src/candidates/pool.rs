//! The worker pool: primaries handed out to a bounded set of scoped std threads, decided in
//! candidate order by the calling thread (which computes primaries while it waits), with spare
//! threads serving replacement tries ahead on the speculation board. The outcome does not depend
//! on the thread count: only wall time does.

use super::tries::{AcceptedRoute, Decided, Primary, Shared, TryBoard, TryKey};
use super::{Candidate, CandidateStatus};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Condvar, Mutex};

/// Plans every candidate of `shared` on up to `threads` threads (see
/// [`super::plan_candidates_with`]). With `probe`, candidates are only decided once some primary has
/// found a path or was stopped; if every primary found nothing the answer is `None` and
/// `on_candidate` was never called (the tool scene closes every way).
pub(super) fn run_pipeline(
    shared: &Shared<'_>,
    threads: usize,
    probe: bool,
    on_candidate: &mut dyn FnMut(&Candidate),
) -> Option<Vec<Candidate>> {
    let n = shared.request.candidates;
    let threads = threads.clamp(1, n as usize);
    let slots: Mutex<Vec<Option<Primary>>> = Mutex::new((0..n).map(|_| None).collect());
    let ready = Condvar::new();
    let next = AtomicUsize::new(0);
    // Replacement tries, run ahead by threads that have no primary left.
    let board = TryBoard::new();
    let run_try = |key: &TryKey, cancel: &AtomicBool| shared.run_try(&board, key, cancel);
    let lookahead = threads as u32 - 1;
    let claim_and_run = |shared: &Shared<'_>| -> bool {
        let i = next.fetch_add(1, Ordering::Relaxed);
        if i >= n as usize {
            return false;
        }
        let p = shared.primary(i as u32);
        // A primary that found nothing will certainly be rerun, and one the arm cannot follow
        // repaired (unless stopped): spare threads may start now.
        if let Some(r) = &p.route
            && !r.stopped
            && shared.resolved.tries[i] > 0
        {
            let arm_keep_out = if p.timed.is_none() {
                Some(Vec::new())
            } else {
                shared
                    .arm_repair_centre(p.reach.as_ref().filter(|r| r.checked))
                    .map(|c| vec![c])
            };
            if let Some(arm_keep_out) = arm_keep_out {
                let key = TryKey {
                    candidate: i as u32,
                    k: 0,
                    iterations: r.iterations_run.max(1),
                    after_no_path: u32::from(p.timed.is_none()),
                    keep_out: None,
                    arm_keep_out,
                };
                let rank = key.rank();
                board.push_certain(key, rank);
            }
        }
        if let Ok(mut s) = slots.lock() {
            s[i] = Some(p);
        }
        ready.notify_all();
        true
    };
    let mut out: Vec<Candidate> = Vec::with_capacity(n as usize);
    let mut accepted: Vec<AcceptedRoute> = Vec::with_capacity(n as usize);
    // Without a probe every primary is decided as soon as it is in; with one, primaries wait
    // in `held` until one shows the scene has a way.
    let mut viable = !probe;
    let mut held: Vec<Primary> = Vec::new();
    std::thread::scope(|scope| {
        for _ in 1..threads {
            scope.spawn(|| {
                while claim_and_run(shared) {}
                board.serve(&run_try);
            });
        }
        // However this thread leaves the scope (a panic included), the spare threads stop.
        let _close = board.closer();
        // This thread finalizes in order, and computes primaries while it waits.
        for i in 0..n {
            let primary = loop {
                let taken = slots.lock().ok().and_then(|mut s| s[i as usize].take());
                if let Some(p) = taken {
                    break p;
                }
                if !claim_and_run(shared) {
                    // Everything is claimed: wait for the owner of slot i.
                    let guard = slots.lock();
                    if let Ok(mut g) = guard {
                        while g[i as usize].is_none() {
                            match ready.wait(g) {
                                Ok(ng) => g = ng,
                                Err(_) => return,
                            }
                        }
                    }
                }
            };
            viable = viable
                || primary.timed.is_some()
                || primary.route.as_ref().is_some_and(|r| r.stopped);
            held.push(primary);
            if !viable {
                continue;
            }
            // Held primaries (all but the last found nothing) are decided now, in order.
            for primary in held.drain(..) {
                let i = out.len() as u32;
                let Decided {
                    candidate: c,
                    resampled,
                } = shared.finalize(i, primary, &accepted, &board, lookahead);
                if c.status == CandidateStatus::Ok {
                    accepted.push(AcceptedRoute {
                        index: i,
                        resampled,
                    });
                }
                on_candidate(&c);
                out.push(c);
            }
        }
    });
    viable.then_some(out)
}
