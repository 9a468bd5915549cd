//! A board of pure jobs that spare threads run ahead of the thread that needs their results.
//!
//! Contract:
//! - A job is a key; its result is a pure function of the key (`run(key, cancel)`), so a result
//!   computed early, by any thread, is the result the consumer would have computed itself. The
//!   board only moves work in time: it never changes what a consumer gets for a key.
//! - Jobs are *certain* (the consumer will ask for them unless the plan is stopped) or *guesses*
//!   (the consumer may ask for them). [`Board::guess`] replaces the guesses as a whole; a guess
//!   that is dropped while running is cancelled through its flag and its result is discarded, so
//!   a result cut short by cancellation never reaches anyone.
//! - Pending jobs are served lowest [`Rank`] first (earlier candidates, then earlier tries).
//! - [`Board::obtain`] takes a finished result, runs a pending or unknown key on the calling
//!   thread, or, while another thread runs the key, runs other pending jobs or waits.
//! - [`Board::close`] cancels everything and makes [`Board::serve`] return.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};

/// Serving order: lower first.
pub(super) type Rank = (u32, u32);

enum State<R> {
    Pending,
    Running(Arc<AtomicBool>),
    Done(R),
}

struct Job<K, R> {
    id: u64,
    key: K,
    rank: Rank,
    certain: bool,
    state: State<R>,
}

struct Inner<K, R> {
    jobs: Vec<Job<K, R>>,
    next_id: u64,
    closed: bool,
}

/// The board (see the module contract).
pub(super) struct Board<K, R> {
    inner: Mutex<Inner<K, R>>,
    changed: Condvar,
}

impl<K: PartialEq + Clone, R> Inner<K, R> {
    fn position(&self, key: &K) -> Option<usize> {
        self.jobs.iter().position(|j| j.key == *key)
    }

    /// The pending job to serve next, claimed (marked running) with its cancel flag.
    fn claim_next(&mut self) -> Option<(u64, K, Arc<AtomicBool>)> {
        let job = self
            .jobs
            .iter_mut()
            .filter(|j| matches!(j.state, State::Pending))
            .min_by_key(|j| (j.rank, j.id))?;
        let cancel = Arc::new(AtomicBool::new(false));
        job.state = State::Running(Arc::clone(&cancel));
        Some((job.id, job.key.clone(), cancel))
    }

    fn push(&mut self, key: K, rank: Rank, certain: bool) {
        let id = self.next_id;
        self.next_id += 1;
        self.jobs.push(Job {
            id,
            key,
            rank,
            certain,
            state: State::Pending,
        });
    }

    fn remove_where(&mut self, mut pred: impl FnMut(&Job<K, R>) -> bool) {
        self.jobs.retain(|j| {
            let drop = pred(j);
            if drop && let State::Running(cancel) = &j.state {
                cancel.store(true, Ordering::Relaxed);
            }
            !drop
        });
    }
}

impl<K: PartialEq + Clone, R> Board<K, R> {
    /// An empty, open board.
    pub(super) fn new() -> Self {
        Board {
            inner: Mutex::new(Inner {
                jobs: Vec::new(),
                next_id: 0,
                closed: false,
            }),
            changed: Condvar::new(),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner<K, R>> {
        // A panic on another thread ends the whole plan (the scope re-raises it); the state
        // is still consistent for the threads that unwind past here.
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn wait<'g>(&self, g: MutexGuard<'g, Inner<K, R>>) -> MutexGuard<'g, Inner<K, R>> {
        self.changed.wait(g).unwrap_or_else(PoisonError::into_inner)
    }

    /// Adds `key` as certain work unless it is already on the board (a guess becomes certain).
    pub(super) fn push_certain(&self, key: K, rank: Rank) {
        let mut g = self.lock();
        if g.closed {
            return;
        }
        match g.position(&key) {
            Some(i) => g.jobs[i].certain = true,
            None => g.push(key, rank, true),
        }
        drop(g);
        self.changed.notify_all();
    }

    /// Makes `guesses` the board's guesses: ones already there keep their state, other earlier
    /// guesses are dropped (cancelled if running).
    pub(super) fn guess(&self, guesses: &[(K, Rank)]) {
        let mut g = self.lock();
        if g.closed {
            return;
        }
        g.remove_where(|j| !j.certain && !guesses.iter().any(|(k, _)| *k == j.key));
        for (key, rank) in guesses {
            if g.position(key).is_none() {
                g.push(key.clone(), *rank, false);
            }
        }
        drop(g);
        self.changed.notify_all();
    }

    /// Drops every job whose key `pred` matches (cancelling running ones).
    pub(super) fn drop_where(&self, pred: impl Fn(&K) -> bool) {
        self.lock().remove_where(|j| pred(&j.key));
    }

    /// Runs a claimed job and stores its result unless it was cancelled meanwhile.
    fn run_claimed<'g>(
        &'g self,
        g: MutexGuard<'g, Inner<K, R>>,
        (id, key, cancel): (u64, K, Arc<AtomicBool>),
        run: &impl Fn(&K, &AtomicBool) -> R,
    ) -> MutexGuard<'g, Inner<K, R>> {
        drop(g);
        // If `run` panics, the job leaves the board, so that a thread waiting for it runs it
        // itself (and meets the panic) instead of waiting forever.
        let unclaim = Unclaim { board: self, id };
        let result = run(&key, &cancel);
        std::mem::forget(unclaim);
        let mut g = self.lock();
        if !cancel.load(Ordering::Relaxed)
            && let Some(job) = g.jobs.iter_mut().find(|j| j.id == id)
        {
            job.state = State::Done(result);
        }
        self.changed.notify_all();
        g
    }

    /// The result for `key` (see the module contract). `run` is called with a flag that is
    /// never set when this thread runs the key for itself.
    pub(super) fn obtain(&self, key: &K, run: &impl Fn(&K, &AtomicBool) -> R) -> R {
        let never = AtomicBool::new(false);
        let mut g = self.lock();
        loop {
            let Some(i) = g.position(key) else {
                drop(g);
                return run(key, &never);
            };
            match g.jobs[i].state {
                State::Done(_) => {
                    if let State::Done(r) = g.jobs.swap_remove(i).state {
                        return r;
                    }
                }
                State::Pending => {
                    g.jobs.swap_remove(i);
                    drop(g);
                    return run(key, &never);
                }
                State::Running(_) => match g.claim_next() {
                    // Someone else runs it: help with other work meanwhile.
                    Some(claimed) => g = self.run_claimed(g, claimed, run),
                    None => g = self.wait(g),
                },
            }
        }
    }

    /// Runs pending jobs until the board is closed (a spare thread's loop).
    pub(super) fn serve(&self, run: &impl Fn(&K, &AtomicBool) -> R) {
        let mut g = self.lock();
        while !g.closed {
            match g.claim_next() {
                Some(claimed) => g = self.run_claimed(g, claimed, run),
                None => g = self.wait(g),
            }
        }
    }

    /// A guard that closes the board when dropped.
    pub(super) fn closer(&self) -> Closer<'_, K, R> {
        Closer(self)
    }

    /// Cancels every job and releases the serving threads.
    pub(super) fn close(&self) {
        let mut g = self.lock();
        g.closed = true;
        g.remove_where(|_| true);
        drop(g);
        self.changed.notify_all();
    }
}

/// Closes its board when dropped (see [`Board::closer`]).
pub(super) struct Closer<'b, K: PartialEq + Clone, R>(&'b Board<K, R>);

impl<K: PartialEq + Clone, R> Drop for Closer<'_, K, R> {
    fn drop(&mut self) {
        self.0.close();
    }
}

/// Removes a running job from its board if dropped (only on unwinding: it is forgotten
/// otherwise).
struct Unclaim<'b, K: PartialEq + Clone, R> {
    board: &'b Board<K, R>,
    id: u64,
}

impl<K: PartialEq + Clone, R> Drop for Unclaim<'_, K, R> {
    fn drop(&mut self) {
        let id = self.id;
        self.board.lock().remove_where(|j| j.id == id);
        self.board.changed.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicU32;

    /// A job whose result is its key squared, counting how often it really ran.
    fn square(calls: &AtomicU32) -> impl Fn(&u32, &AtomicBool) -> u64 + '_ {
        move |k, _| {
            calls.fetch_add(1, Ordering::Relaxed);
            u64::from(*k) * u64::from(*k)
        }
    }

    #[test]
    fn obtain_runs_unknown_and_pending_keys_on_the_caller() {
        let board: Board<u32, u64> = Board::new();
        let calls = AtomicU32::new(0);
        assert_eq!(board.obtain(&7, &square(&calls)), 49);
        board.push_certain(3, (0, 3));
        assert_eq!(board.obtain(&3, &square(&calls)), 9);
        assert_eq!(calls.load(Ordering::Relaxed), 2);
        // Taken jobs leave the board.
        assert!(board.lock().jobs.is_empty());
    }

    #[test]
    fn a_served_result_is_taken_without_running_again() {
        let board: Board<u32, u64> = Board::new();
        let calls = AtomicU32::new(0);
        let run = square(&calls);
        board.push_certain(5, (0, 5));
        board.guess(&[(6, (0, 6))]);
        std::thread::scope(|s| {
            s.spawn(|| board.serve(&run));
            // Wait until the server thread has finished both, then take them.
            loop {
                let g = board.lock();
                let done = g.jobs.iter().all(|j| matches!(j.state, State::Done(_)));
                drop(g);
                if done {
                    break;
                }
                std::thread::yield_now();
            }
            assert_eq!(board.obtain(&5, &run), 25);
            assert_eq!(board.obtain(&6, &run), 36);
            board.close();
        });
        assert_eq!(calls.load(Ordering::Relaxed), 2);
    }

    #[test]
    fn new_guesses_replace_old_ones_but_keep_certain_work() {
        let board: Board<u32, u64> = Board::new();
        board.push_certain(1, (0, 1));
        board.guess(&[(2, (0, 2)), (3, (0, 3))]);
        board.guess(&[(3, (0, 3)), (4, (0, 4))]);
        let mut keys: Vec<u32> = board.lock().jobs.iter().map(|j| j.key).collect();
        keys.sort_unstable();
        assert_eq!(keys, vec![1, 3, 4]);
        // A guess that is pushed as certain survives the next guesses.
        board.push_certain(4, (0, 4));
        board.guess(&[]);
        let mut keys: Vec<u32> = board.lock().jobs.iter().map(|j| j.key).collect();
        keys.sort_unstable();
        assert_eq!(keys, vec![1, 4]);
    }

    #[test]
    fn a_dropped_running_guess_is_cancelled_and_its_result_discarded() {
        let board: Board<u32, u64> = Board::new();
        let started = AtomicBool::new(false);
        let saw_cancel = AtomicBool::new(false);
        let run = |k: &u32, cancel: &AtomicBool| -> u64 {
            if *k == 9 {
                started.store(true, Ordering::Relaxed);
                while !cancel.load(Ordering::Relaxed) {
                    std::thread::yield_now();
                }
                saw_cancel.store(true, Ordering::Relaxed);
                return 0; // a cut-short result, which must never be handed out
            }
            u64::from(*k)
        };
        board.guess(&[(9, (0, 9))]);
        std::thread::scope(|s| {
            s.spawn(|| board.serve(&run));
            while !started.load(Ordering::Relaxed) {
                std::thread::yield_now();
            }
            board.guess(&[]);
            while !saw_cancel.load(Ordering::Relaxed) {
                std::thread::yield_now();
            }
            // Asking for the key now runs it afresh on this thread, with a flag never set.
            let fresh = |k: &u32, cancel: &AtomicBool| -> u64 {
                assert!(!cancel.load(Ordering::Relaxed));
                u64::from(*k) + 100
            };
            assert_eq!(board.obtain(&9, &fresh), 109);
            board.close();
        });
    }

    #[test]
    fn pending_jobs_are_served_lowest_rank_first() {
        let board: Board<u32, u64> = Board::new();
        board.push_certain(30, (3, 0));
        board.push_certain(11, (1, 1));
        board.guess(&[(10, (1, 0))]);
        let order = Mutex::new(Vec::new());
        let run = |k: &u32, _: &AtomicBool| -> u64 {
            order
                .lock()
                .unwrap_or_else(PoisonError::into_inner)
                .push(*k);
            0
        };
        std::thread::scope(|s| {
            s.spawn(|| board.serve(&run));
            loop {
                let g = board.lock();
                let pending = g.jobs.iter().any(|j| !matches!(j.state, State::Done(_)));
                drop(g);
                if !pending {
                    break;
                }
                std::thread::yield_now();
            }
            board.close();
        });
        assert_eq!(
            order.into_inner().unwrap_or_else(PoisonError::into_inner),
            vec![10, 11, 30]
        );
    }
}
