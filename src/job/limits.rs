//! The memory the process may have, as the system limits it: a budget
//! above it would end in a failed allocation (an abort), so the budget is
//! lowered to fit, and the report says so.
//!
//! - `RLIMIT_DATA` (`prlimit --data`, `ulimit -d`) counts the heap and the
//!   private writable maps — the anonymous memory the budget is about — and
//!   `RLIMIT_AS` every map; a quarter of the limit (at least 64 MiB) is left
//!   for code, stacks, the allocator's slack and the read-only input maps.
//! - A cgroup's `memory.max` (v2) or `memory.limit_in_bytes` (v1), as in a
//!   container, counts the page cache of the input and of the temp files
//!   too: half of it is left for them.

use serde::Serialize;

/// A limit on the process's memory and where it comes from.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Limit {
    pub bytes: u64,
    /// `RLIMIT_DATA`, `RLIMIT_AS` or the cgroup file read.
    pub source: String,
    /// The largest budget under it.
    pub budget: u64,
}

/// The tightest limit on this process's memory, if any.
pub fn memory_limit() -> Option<Limit> {
    let mut limits = Vec::new();
    for (resource, name) in [
        (libc::RLIMIT_DATA, "RLIMIT_DATA (prlimit --data, ulimit -d)"),
        (libc::RLIMIT_AS, "RLIMIT_AS (prlimit --as, ulimit -v)"),
    ] {
        if let Some(bytes) = rlimit(resource) {
            limits.push(Limit {
                bytes,
                source: name.to_string(),
                budget: bytes.saturating_sub((bytes / 4).max(64 << 20)),
            });
        }
    }
    limits.extend(cgroup_memory_limit());
    limits.into_iter().min_by_key(|l| l.budget)
}

/// The cgroup's memory limit, if any (it counts the page cache too).
pub fn cgroup_memory_limit() -> Option<Limit> {
    CGROUP_MEMORY_FILES.iter().find_map(|path| {
        cgroup_limit(path).map(|bytes| Limit {
            bytes,
            source: format!("the cgroup's {path}"),
            budget: bytes / 2,
        })
    })
}

/// cgroup v2's and v1's memory limit files.
const CGROUP_MEMORY_FILES: [&str; 2] = [
    "/sys/fs/cgroup/memory.max",
    "/sys/fs/cgroup/memory/memory.limit_in_bytes",
];

/// The soft limit of `resource`, when finite.
fn rlimit(resource: libc::__rlimit_resource_t) -> Option<u64> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes the struct it is given.
    let ok = unsafe { libc::getrlimit(resource, &mut r) } == 0;
    (ok && r.rlim_cur != libc::RLIM_INFINITY).then_some(r.rlim_cur)
}

/// A cgroup memory limit file's value, when it holds a number below the
/// "no limit" values (`max`, or v1's page-rounded i64::MAX).
fn cgroup_limit(path: &str) -> Option<u64> {
    let text = std::fs::read_to_string(path).ok()?;
    let v: u64 = text.trim().parse().ok()?;
    (v < 1 << 60).then_some(v)
}

/// Below this `RLIMIT_DATA` or `RLIMIT_AS` the in-memory path, too, has
/// the allocator give large blocks back
/// ([`crate::ooc::engine::give_back_large_blocks`]; the tiled engine does on
/// every run). These limits count address space, touched or not, and
/// glibc's malloc keeps freed large blocks in its heap once its dynamic mmap
/// threshold has grown (up to 32 MiB): under a small limit that slack is
/// what ends the run. A 200 000-point dense scan at 128 MiB (a 64 MiB
/// budget) aborted in 3 runs of 5 on a failed allocation, its peak RSS
/// 90 MiB; with the threshold fixed at 1 MiB, 4 runs of 4 fit.
const SMALL_LIMIT: u64 = 512 << 20;

/// The budget to use for a requested one: lowered to fit the limit, with
/// the limit when it was lowered. Under a small address-space limit the
/// allocator is tuned to keep its slack small.
pub fn fit_budget(requested: u64) -> (u64, Option<Limit>) {
    let space = [libc::RLIMIT_DATA, libc::RLIMIT_AS]
        .into_iter()
        .filter_map(rlimit)
        .min();
    if space.is_some_and(|l| l < SMALL_LIMIT) {
        crate::ooc::engine::give_back_large_blocks();
    }
    match memory_limit() {
        Some(l) if l.budget < requested => (l.budget.max(16 << 20), Some(l)),
        _ => (requested, None),
    }
}
