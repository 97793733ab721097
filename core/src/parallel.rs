//! Tasks spread over every thread of a pool: the stages' per-frame parallel work.
//!
//! A rayon parallel iterator started after an idle pause — the frames of a 30 Hz pipeline
//! come 33 ms apart — often left the pool's second thread asleep on the 2-vCPU guest the
//! benchmarks run on: a toy of 240 equal rows took 1.02 ms back to back, split evenly, and
//! 1.83 ms after 30 ms idle, every row on one thread in half of the frames (BENCHMARKS.md,
//! issue 15). [`for_each`] wakes each thread of the pool for the work instead
//! (`ThreadPool::broadcast`), and the threads take the next task until none is left, so a
//! task's result never depends on the thread that ran it.

use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Runs `run` on every task, each exactly once: on every thread of `pool`, each taking the
/// next task in order until none is left, or in order on this thread without a pool. Returns
/// once every task has run.
///
/// ```
/// let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
/// let mut squares = vec![0u64; 100];
/// sarex_core::parallel::for_each(Some(&pool), squares.chunks_mut(10).enumerate(), |(i, chunk)| {
///     for (j, out) in chunk.iter_mut().enumerate() {
///         let x = (10 * i + j) as u64;
///         *out = x * x;
///     }
/// });
/// assert_eq!(squares[99], 99 * 99);
/// ```
pub fn for_each<T: Send>(
    pool: Option<&rayon::ThreadPool>,
    tasks: impl IntoIterator<Item = T>,
    run: impl Fn(T) + Sync,
) {
    let Some(pool) = pool else {
        tasks.into_iter().for_each(run);
        return;
    };
    let tasks: Vec<Mutex<Option<T>>> = tasks.into_iter().map(|t| Mutex::new(Some(t))).collect();
    let next = AtomicUsize::new(0);
    pool.broadcast(|_| {
        while let Some(task) = tasks.get(next.fetch_add(1, Ordering::Relaxed)) {
            // (each index is taken by one thread, so the lock is never contended)
            let taken = task.lock().map(|mut t| t.take()).unwrap_or(None);
            if let Some(task) = taken {
                run(task);
            }
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every task runs once, on any number of threads or none, and its output is where it
    /// wrote it.
    #[test]
    fn every_task_runs_once_whatever_the_threads() {
        for threads in [None, Some(1), Some(2), Some(3)] {
            let pool = threads.map(|n| rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap());
            for tasks in [0usize, 1, 2, 7, 64] {
                let mut out = vec![0usize; tasks * 3];
                let runs = AtomicUsize::new(0);
                for_each(pool.as_ref(), out.chunks_mut(3).enumerate(), |(i, chunk)| {
                    runs.fetch_add(1, Ordering::Relaxed);
                    chunk.iter_mut().for_each(|x| *x += i + 1);
                });
                assert_eq!(runs.into_inner(), tasks, "{threads:?} threads, {tasks} tasks");
                let expected: Vec<usize> = (0..tasks).flat_map(|i| [i + 1; 3]).collect();
                assert_eq!(out, expected, "{threads:?} threads, {tasks} tasks");
            }
        }
    }

    /// With a pool, the tasks are spread over its threads: with tasks that wait for each
    /// other two at a time, one thread alone could not finish.
    #[test]
    fn a_pool_of_two_runs_two_tasks_at_once() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let barrier = std::sync::Barrier::new(2);
        let threads = Mutex::new(std::collections::HashSet::new());
        for_each(Some(&pool), 0..4, |_| {
            barrier.wait();
            threads.lock().unwrap().insert(std::thread::current().id());
        });
        assert_eq!(threads.into_inner().unwrap().len(), 2);
    }
}
