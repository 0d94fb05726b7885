//! Work split over threads where a shot's CPU stages leave cores idle: while the decode runs no
//! render is in flight (unless the next batch is drawn ahead), so on lavapipe its rasteriser
//! threads wait too. [`ranges`] runs a function over contiguous ranges of `0..n`, the first on
//! the caller's thread and the others on rayon's global pool (persistent threads: a job starts in
//! microseconds, a new thread here took about 60), and returns the results in the ranges' order,
//! so whatever a caller builds from them is the same, in the same order, however many threads
//! ran.

use std::ops::Range;

/// Most threads a split uses by default.
pub const MAX_THREADS: usize = 4;

/// The threads a split uses by default: the machine's cores, at most [`MAX_THREADS`].
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |t| t.get().min(MAX_THREADS))
}

/// `f` over `0..n` split into at most `threads` contiguous ranges (one range, on this thread,
/// when `n < from` or `threads <= 1`; the others on rayon's global pool), the results in
/// order. A panic in a range is raised again here.
pub fn ranges<R: Send>(
    n: usize,
    threads: usize,
    from: usize,
    f: impl Fn(Range<usize>) -> R + Sync,
) -> Vec<R> {
    let threads = if n >= from { threads.min(n) } else { 1 };
    if threads <= 1 {
        return vec![f(0..n)];
    }
    let chunk = n.div_ceil(threads);
    let mut out: Vec<Option<R>> = (0..n.div_ceil(chunk)).map(|_| None).collect();
    let f = &f;
    // The first range runs here, the others on the pool's threads.
    let (first, rest) = out.split_at_mut(1);
    rayon_core::scope(|scope| {
        for (k, slot) in rest.iter_mut().enumerate() {
            let start = (k + 1) * chunk;
            scope.spawn(move |_| *slot = Some(f(start..(start + chunk).min(n))));
        }
        first[0] = Some(f(0..chunk.min(n)));
    });
    out.into_iter().flatten().collect()
}

#[cfg(test)]
mod tests {
    use super::ranges;

    #[test]
    fn the_ranges_tile_the_items_in_order_whatever_the_thread_count() {
        for n in [0, 1, 5, 64, 1000] {
            for threads in [1, 2, 3, 4, 7, 2000] {
                let parts = ranges(n, threads, 0, |r| r);
                assert!(parts.len() <= threads.max(1), "{n} {threads}: {parts:?}");
                let flat: Vec<usize> = parts.into_iter().flatten().collect();
                assert_eq!(
                    flat,
                    (0..n).collect::<Vec<_>>(),
                    "{n} items, {threads} threads"
                );
            }
        }
        // Below `from`, one range on the caller's thread.
        let main = std::thread::current().id();
        let parts = ranges(100, 4, 101, |r| (r, std::thread::current().id()));
        assert_eq!(parts, vec![(0..100, main)]);
    }
}
