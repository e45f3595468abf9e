//! Work spread over threads (feature `std`): the number of threads the machine offers, asked
//! once per process, and the split of a batch into contiguous parts for scoped threads.
//!
//! `std::thread::available_parallelism` reads the cgroup's CPU quota on Linux (several files,
//! tens of microseconds); a batch call asks [`available_threads`], which asks the OS once and
//! keeps the answer.

use std::sync::OnceLock;

/// The number of threads the machine offers this process (`available_parallelism`, 1 if the
/// OS cannot tell), asked once and then kept.
pub fn available_threads() -> usize {
    static THREADS: OnceLock<usize> = OnceLock::new();
    *THREADS.get_or_init(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// How many threads to give `items` pieces of work of which each thread should get at least
/// `min_per_thread`, with at most `threads` threads (0: [`available_threads`]): at least 1.
pub fn threads_for(items: usize, min_per_thread: usize, threads: usize) -> usize {
    let cap = if threads == 0 {
        available_threads()
    } else {
        threads
    };
    cap.min(items / min_per_thread.max(1)).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_batches_stay_on_one_thread() {
        assert_eq!(threads_for(10, 1 << 16, 8), 1);
        assert_eq!(threads_for(0, 1 << 16, 8), 1);
        assert_eq!(threads_for(3 << 16, 1 << 16, 2), 2);
        assert_eq!(threads_for(3 << 16, 1 << 16, 8), 3);
        assert!(threads_for(usize::MAX, 1, 0) == available_threads());
        assert_eq!(available_threads(), available_threads());
    }
}
