//! The engine's one pipeline shape: load the next item on another thread
//! while this one consumes the current. Used by the noise estimate (bins),
//! the regions stage (tiles) and every sweep (stored regions), so that the
//! serial part of a load (decompression, reading) overlaps the parallel
//! part of the work on the previous item.

use crate::{Error, Result};
use std::sync::atomic::{AtomicBool, Ordering};

/// Runs `consume` on `load(i)` for i in 0..n, loading the next item on
/// another thread while the current one is consumed: a bounded channel of
/// one item gives the back-pressure that bounds memory.
pub(super) fn prefetch<T: Send>(
    n: usize,
    load: impl Fn(usize) -> Result<T> + Sync,
    consume: impl FnMut(usize, T) -> Result<()>,
) -> Result<()> {
    prefetch_each(n, |i, emit| emit(load(i)?), consume)
}

/// [`prefetch`] where loading index `i` may give any number of items, each
/// handed on (`emit`) as soon as it is made: a loader that waits for memory
/// ([`super::ledger`]) must not hold items of its own meanwhile.
///
/// When `consume` fails, the items still queued are dropped and the loader
/// is stopped at its next `emit` (which then fails), so memory the loader
/// waits for is given back and the error returns.
pub(super) fn prefetch_each<T: Send>(
    n: usize,
    load: impl Fn(usize, &mut dyn FnMut(T) -> Result<()>) -> Result<()> + Sync,
    mut consume: impl FnMut(usize, T) -> Result<()>,
) -> Result<()> {
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        let (tx, rx) = crossbeam::channel::bounded::<(usize, Result<T>)>(1);
        let (load, stop) = (&load, &stop);
        s.spawn(move || {
            for i in 0..n {
                let mut emit = |item: T| {
                    if stop.load(Ordering::Relaxed) || tx.send((i, Ok(item))).is_err() {
                        return Err(stopped());
                    }
                    Ok(())
                };
                if let Err(e) = load(i, &mut emit) {
                    let _ = tx.send((i, Err(e)));
                    break;
                }
            }
        });
        let mut result = Ok(());
        for (i, item) in rx.iter() {
            if let Err(e) = item.and_then(|item| consume(i, item)) {
                result = Err(e);
                break;
            }
        }
        if result.is_err() {
            stop.store(true, Ordering::Relaxed);
            // Drops what is queued and what the loader sends until it sees
            // the stop; ends when it has.
            for _ in rx.iter() {}
        }
        result
    })
}

/// The loader's error once the consumer has stopped (the consumer's own
/// error is the one returned).
fn stopped() -> Error {
    Error::InvalidParameter {
        name: "out-of-core",
        what: "internal: the consumer of a pipeline stopped".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn items_arrive_in_order_and_a_failed_consumer_stops_the_loader() {
        let mut seen = Vec::new();
        prefetch_each(
            3,
            |i, emit| {
                emit(i * 10)?;
                emit(i * 10 + 1)
            },
            |_, x| {
                seen.push(x);
                Ok(())
            },
        )
        .unwrap();
        assert_eq!(seen, [0, 1, 10, 11, 20, 21]);

        let loaded = std::sync::atomic::AtomicUsize::new(0);
        let r = prefetch_each(
            1000,
            |i, emit| {
                loaded.fetch_add(1, Ordering::Relaxed);
                emit(i)
            },
            |_, x| {
                if x == 2 {
                    return Err(Error::Incompatible("stop".into()));
                }
                Ok(())
            },
        );
        assert!(matches!(r, Err(Error::Incompatible(_))));
        assert!(loaded.load(Ordering::Relaxed) < 1000);
    }
}
