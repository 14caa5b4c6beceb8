//! Independent model runs spread over the cores: each result lands at its input's index, so the output is
//! the same whatever the thread count or scheduling (runs share nothing and are deterministic).

use std::sync::atomic::{AtomicUsize, Ordering};

/// Worker threads: HAULMON_THREADS when set (1 = run in the calling thread), else every core.
pub fn threads() -> usize {
    std::env::var("HAULMON_THREADS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

/// `f` of every item, in the items' order, computed on up to [`threads`] scoped threads that take the
/// next item as they finish one (runs differ in length, so a static split would leave cores idle).
pub fn map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let workers = threads().min(items.len());
    if workers <= 1 {
        return items.iter().map(f).collect();
    }
    let next = AtomicUsize::new(0);
    let mut done: Vec<(usize, R)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                scope.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(item) = items.get(i) else {
                            return mine;
                        };
                        mine.push((i, f(item)));
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            // A panic in `f` is the caller's panic, as it would be without threads.
            .flat_map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    });
    done.sort_unstable_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, r)| r).collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn results_keep_the_items_order() {
        let items: Vec<u64> = (0..57).collect();
        // Uneven work, so threads finish out of order.
        let got = super::map(&items, |&i| {
            (0..(i % 7) * 10_000).fold(i, |a, b| a.wrapping_add(b) % 1_000_003)
        });
        let want: Vec<u64> = items
            .iter()
            .map(|&i| (0..(i % 7) * 10_000).fold(i, |a, b| a.wrapping_add(b) % 1_000_003))
            .collect();
        assert_eq!(got, want);
        assert!(super::map(&[] as &[u8], |_| 0).is_empty());
    }
}
