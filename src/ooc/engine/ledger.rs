//! The regions' share of the budget, held by accounting rather than by
//! prediction. The tile planner sizes tiles from the memory model
//! ([`super::budget`]), which assumes the halo band of a surface; a scan
//! whose halos are wider than that (a noisy slab many spacings thick, where
//! each k-NN ball is a volume) builds regions several times the model's
//! size. So every region in memory holds a [`Lease`] on the ledger for its
//! points at the model's bytes a point, taken as it grows, and a region
//! that would take the ledger past its capacity waits until the regions
//! before it are done: fewer regions in flight, never more memory. A region
//! larger than the whole capacity is refused ([`Lease::grow_to`] returns
//! `false`), and its tile is built as smaller regions instead
//! ([`super::regions`]).
//!
//! Only loaders wait (the thread that builds or decodes the next region);
//! the threads that consume regions never do, so a wait always ends: what
//! it waits for is held by regions that are being consumed or queued for
//! it. Cost: a mutex and a condition variable touched a few times a region.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};

/// Makes the allocator map every large block (1 MiB or more) on its own and
/// unmap it when freed, so that the memory the leases give back leaves the
/// process. glibc's malloc otherwise raises its mmap threshold (up to
/// 32 MiB) as large blocks are freed, and keeps later ones in its heaps,
/// where a freed region's buffers stay resident and, under `prlimit
/// --data`, count against the limit. Measured on a dense 2 M-point scan at
/// `--memory 256M` (k = 128, one pass): peak anonymous RSS 586 MB with the
/// threshold free, 322 MB fixed. It costs page faults where buffers would
/// have been reused: 1.08x the wall time on a 2 M-point LiDAR scene out of
/// core at the default budget (farm-bench, 3 pairs). Process-wide and
/// idempotent; the tiled engine sets it when it starts.
pub fn give_back_large_blocks() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes the allocator's tuning.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 1 << 20);
    }
}

/// The bytes the regions in memory may hold together.
pub(super) struct Ledger {
    capacity: u64,
    state: Mutex<State>,
    changed: Condvar,
}

#[derive(Default)]
struct State {
    /// Bytes held by all leases.
    used: u64,
    /// Counts every release and [`Ledger::notify`], so a waiter that looked
    /// for memory to reclaim outside the lock sees what changed meanwhile.
    generation: u64,
    /// The most bytes held at once.
    peak: u64,
}

impl Ledger {
    pub fn new(capacity: u64) -> Arc<Ledger> {
        Arc::new(Ledger {
            capacity,
            state: Mutex::new(State::default()),
            changed: Condvar::new(),
        })
    }

    pub fn capacity(&self) -> u64 {
        self.capacity
    }

    /// The most bytes the leases held at once.
    pub fn peak(&self) -> u64 {
        self.lock().peak
    }

    /// An empty lease.
    pub fn lease(self: &Arc<Ledger>) -> Lease {
        Lease {
            ledger: Arc::clone(self),
            bytes: 0,
        }
    }

    /// Wakes the waiters: memory they may reclaim has appeared (a spare
    /// region's buffers returned to a pool).
    pub fn notify(&self) {
        let mut s = self.lock();
        s.generation += 1;
        self.changed.notify_all();
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// Bytes held on a [`Ledger`], given back when dropped.
pub(super) struct Lease {
    ledger: Arc<Ledger>,
    bytes: u64,
}

impl Lease {
    #[cfg(test)]
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// Holds at least `bytes`, waiting while the other leases hold what
    /// it needs; `reclaim` is asked first to free memory held for reuse
    /// (it returns whether it freed any). `false`, at once, when `bytes`
    /// exceed the ledger's whole capacity: no wait could give them.
    pub fn grow_to(&mut self, bytes: u64, reclaim: &mut dyn FnMut() -> bool) -> bool {
        if bytes <= self.bytes {
            return true;
        }
        if bytes > self.ledger.capacity {
            return false;
        }
        let more = bytes - self.bytes;
        loop {
            let seen = {
                let mut s = self.ledger.lock();
                if s.used + more <= self.ledger.capacity {
                    s.used += more;
                    s.peak = s.peak.max(s.used);
                    self.bytes = bytes;
                    return true;
                }
                s.generation
            };
            if reclaim() {
                continue;
            }
            let mut s = self.ledger.lock();
            while s.generation == seen {
                s = self
                    .ledger
                    .changed
                    .wait(s)
                    .unwrap_or_else(|p| p.into_inner());
            }
        }
    }

    /// Holds at least `bytes` without waiting, past the capacity if need
    /// be: for small regions built in parallel by one loader, where a wait
    /// could be for memory the same loader holds. Later waiters see it.
    pub fn charge_to(&mut self, bytes: u64) {
        if bytes <= self.bytes {
            return;
        }
        let mut s = self.ledger.lock();
        s.used += bytes - self.bytes;
        s.peak = s.peak.max(s.used);
        self.bytes = bytes;
    }

    /// Holds at most `bytes`, giving the rest back: memory the holder has
    /// freed (the points a region was built from).
    pub fn shrink_to(&mut self, bytes: u64) {
        if bytes >= self.bytes {
            return;
        }
        let mut s = self.ledger.lock();
        s.used -= self.bytes - bytes;
        s.generation += 1;
        self.bytes = bytes;
        self.ledger.changed.notify_all();
    }
}

impl Drop for Lease {
    fn drop(&mut self) {
        if self.bytes == 0 {
            return;
        }
        let mut s = self.ledger.lock();
        s.used -= self.bytes;
        s.generation += 1;
        self.ledger.changed.notify_all();
    }
}

/// An item with the lease on the memory it holds.
pub(super) struct Leased<T> {
    pub item: T,
    pub lease: Lease,
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn a_lease_waits_for_another_to_be_dropped() {
        let ledger = Ledger::new(100);
        let mut a = ledger.lease();
        assert!(a.grow_to(70, &mut || false));
        let (tx, rx) = std::sync::mpsc::channel();
        let l = Arc::clone(&ledger);
        let waiter = std::thread::spawn(move || {
            let mut b = l.lease();
            assert!(b.grow_to(60, &mut || false));
            tx.send(b.bytes()).unwrap();
        });
        // It cannot have its 60 while 70 of 100 are held.
        assert!(rx.recv_timeout(Duration::from_millis(100)).is_err());
        drop(a);
        assert_eq!(rx.recv_timeout(Duration::from_secs(10)), Ok(60));
        waiter.join().unwrap();
        assert_eq!(ledger.peak(), 70);
    }

    #[test]
    fn a_shrunk_lease_wakes_a_waiter() {
        let ledger = Ledger::new(100);
        let mut a = ledger.lease();
        assert!(a.grow_to(90, &mut || false));
        let (tx, rx) = std::sync::mpsc::channel();
        let l = Arc::clone(&ledger);
        let waiter = std::thread::spawn(move || {
            let mut b = l.lease();
            assert!(b.grow_to(50, &mut || false));
            tx.send(b.bytes()).unwrap();
        });
        assert!(rx.recv_timeout(Duration::from_millis(100)).is_err());
        a.shrink_to(40);
        assert_eq!(rx.recv_timeout(Duration::from_secs(10)), Ok(50));
        waiter.join().unwrap();
        assert_eq!(a.bytes(), 40);
        assert_eq!(ledger.peak(), 90);
    }

    #[test]
    fn more_than_the_capacity_is_refused_without_waiting() {
        let ledger = Ledger::new(100);
        let _held = {
            let mut a = ledger.lease();
            assert!(a.grow_to(50, &mut || false));
            a
        };
        let mut b = ledger.lease();
        assert!(!b.grow_to(101, &mut || false));
        assert_eq!(b.bytes(), 0);
    }

    #[test]
    fn a_waiter_reclaims_memory_held_for_reuse() {
        let ledger = Ledger::new(100);
        let mut pool = vec![ledger.lease()];
        assert!(pool[0].grow_to(80, &mut || false));
        let mut b = ledger.lease();
        assert!(b.grow_to(40, &mut || pool.pop().is_some()));
        assert!(pool.is_empty());
        assert_eq!(ledger.peak(), 80);
    }
}
