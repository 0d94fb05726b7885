//! Work split over threads where a shot's CPU stages leave cores idle: while the decode runs no
//! render is in flight, so on lavapipe its rasteriser threads wait too. [`ranges`] runs a
//! function over contiguous ranges of `0..n` on scoped threads and returns the results in the
//! ranges' order, so whatever a caller builds from them (links, weights) is the same, in the
//! same order, however many threads ran.

use std::ops::Range;

/// Most threads a split uses by default.
pub const MAX_THREADS: usize = 4;

/// The threads a split uses by default: the machine's cores, at most [`MAX_THREADS`].
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |t| t.get().min(MAX_THREADS))
}

/// `f` over `0..n` split into at most `threads` contiguous ranges (one range, on this thread,
/// when `n < from` or `threads <= 1`), the results in order. A panic in a thread is raised
/// again here.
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
    let f = &f;
    // The first range runs here, the others on threads of their own (a thread costs tens of
    // microseconds to start).
    std::thread::scope(|scope| {
        let handles: Vec<_> = (chunk..n)
            .step_by(chunk)
            .map(|first| scope.spawn(move || f(first..(first + chunk).min(n))))
            .collect();
        let mut out = vec![f(0..chunk)];
        out.extend(
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e))),
        );
        out
    })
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
