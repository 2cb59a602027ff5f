//! Progress of a run, as the library reports it: each step begins with its
//! size in points, advances as points are done and ends. The library only
//! calls this trait; drawing it (indicatif bars on a terminal, a Dask
//! dashboard, a log) belongs to the caller.

/// Observer of a run's progress. Every method has an empty default, so an
/// observer implements only what it shows.
pub trait Progress: Sync {
    /// A step of `total` points begins.
    fn begin(&self, _step: &str, _total: u64) {}
    /// `done` more points of the current step are finished.
    fn advance(&self, _done: u64) {}
    /// The step ends.
    fn end(&self, _step: &str) {}
}

/// Progress that shows nothing.
pub struct Silent;
impl Progress for Silent {}
