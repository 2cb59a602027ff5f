//! The engine's one pipeline shape: load the next item on another thread
//! while this one consumes the current. Used by the noise estimate (bins),
//! the regions stage (tiles) and every sweep (stored regions), so that the
//! serial part of a load (decompression, reading) overlaps the parallel
//! part of the work on the previous item.

use crate::Result;

/// Runs `consume` on `load(i)` for i in 0..n, loading the next item on
/// another thread while the current one is consumed: a bounded channel of
/// one item gives the back-pressure that bounds memory.
pub(super) fn prefetch<T: Send>(
    n: usize,
    load: impl Fn(usize) -> Result<T> + Sync,
    mut consume: impl FnMut(usize, T) -> Result<()>,
) -> Result<()> {
    std::thread::scope(|s| {
        let (tx, rx) = crossbeam::channel::bounded::<(usize, Result<T>)>(1);
        let load = &load;
        s.spawn(move || {
            for i in 0..n {
                let item = load(i);
                let failed = item.is_err();
                if tx.send((i, item)).is_err() || failed {
                    break;
                }
            }
        });
        for (i, item) in rx {
            consume(i, item?)?;
        }
        Ok(())
    })
}
