//! The page cache of the files a tiled run streams through: the inputs, the
//! temp files (bins, region states, per-point arrays, decoded inputs) and
//! the output.
//!
//! The engine's own memory is bounded by the budget; these files' pages are
//! the kernel's, reclaimed under pressure, but a container's memory limit
//! counts them, and a 100 M-point run left about 10 GiB of them cached.
//! So the run measures them (pages resident, by `mincore`, reported beside
//! the anonymous RSS) and, once the files outgrow their limit
//! ([`trim_limit`]), *trims* them: `posix_fadvise(DONTNEED)` drops the
//! clean pages no one maps (dirty pages are written back first, by the
//! `msync` the releases start, and go at a later trim). Below the limit
//! nothing is dropped: there the cache is what makes the next pass fast.

use std::fs::File;
use std::path::{Path, PathBuf};

/// The files whose page cache a run measures and trims: the given ones and
/// the files of this process's temp directories in a base directory.
#[derive(Clone, Debug, Default)]
pub struct CachedFiles {
    /// Files, e.g. the inputs.
    pub files: Vec<PathBuf>,
    /// Where this process's temp directories are made
    /// ([`crate::ooc::spill::TempDir`]: `msdenoise-<pid>-<n>`): the engine's
    /// and the decoded inputs' files all count.
    pub temp_base: Option<PathBuf>,
}

/// [`CachedFiles`] against a limit: trimmed only once they outgrow it.
#[derive(Clone, Debug)]
pub struct PageCache {
    pub files: CachedFiles,
    /// Bytes of files above which they are trimmed ([`trim_limit`]).
    pub limit: u64,
}

/// The size of a run's files above which their page cache is trimmed to
/// near the budget: the budget itself where the cache counts against a
/// limit (a cgroup's `memory.max`, as in a container); elsewhere the
/// memory the machine has available at the start (`MemAvailable`), since
/// the kernel reclaims clean cache before anything else and only files
/// larger than what it can hold push other programs' pages out. Trimming
/// below that costs the sweeps their reads from memory: on a 30 M-point
/// LiDAR scene (0.9 GB of LAS, 4.3 GB of temp files, 24 GB machine) the
/// run took 1.25x as long trimmed to its 1 GiB budget (279 s against 223 s;
/// system time 57.6 against 28.2 s), for a cache peak of 1.6 GiB against
/// 5.0 GiB.
pub fn trim_limit(budget: u64) -> u64 {
    if crate::job::limits::cgroup_memory_limit().is_some() {
        return budget;
    }
    mem_available().map_or(budget, |a| a.max(budget))
}

/// `MemAvailable` of `/proc/meminfo`, in bytes.
fn mem_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

impl PageCache {
    /// Trims the files when they are larger than the limit together;
    /// whether they were.
    pub fn trim_if_over(&self) -> bool {
        let over = self.files.size() > self.limit;
        if over {
            self.files.trim();
        }
        over
    }
}

/// Bytes mapped at a time to ask `mincore` about a file: under an address
/// space limit a whole large input could not be mapped at once.
const WINDOW: u64 = 256 << 20;

impl CachedFiles {
    fn each(&self, mut f: impl FnMut(&Path)) {
        for p in &self.files {
            f(p);
        }
        let Some(base) = &self.temp_base else {
            return;
        };
        let ours = format!("msdenoise-{}-", std::process::id());
        let Ok(dirs) = std::fs::read_dir(base) else {
            return;
        };
        for d in dirs.flatten() {
            if !d.file_name().to_string_lossy().starts_with(&ours) {
                continue;
            }
            let Ok(entries) = std::fs::read_dir(d.path()) else {
                continue;
            };
            for e in entries.flatten() {
                if e.file_type().is_ok_and(|t| t.is_file()) {
                    f(&e.path());
                }
            }
        }
    }

    /// The files' total size in bytes.
    pub fn size(&self) -> u64 {
        let mut total = 0;
        self.each(|p| total += std::fs::metadata(p).map_or(0, |m| m.len()));
        total
    }

    /// Bytes of the files now in the page cache (0 where it cannot be
    /// told).
    pub fn resident_bytes(&self) -> u64 {
        let mut total = 0;
        self.each(|p| total += File::open(p).map_or(0, |f| resident(&f)));
        total
    }

    /// Drops the files' clean, unmapped pages from the page cache.
    pub fn trim(&self) {
        self.each(|p| {
            if let Ok(f) = File::open(p) {
                drop_cached(&f);
            }
        });
    }
}

/// Bytes of `file` in the page cache, a window at a time.
#[cfg(unix)]
fn resident(file: &File) -> u64 {
    let len = file.metadata().map_or(0, |m| m.len());
    let page = 4096u64;
    let mut total = 0;
    let mut at = 0;
    while at < len {
        let n = WINDOW.min(len - at);
        // SAFETY: a read-only shared map, only asked which of its pages are
        // resident, never read; the file may change under it harmlessly.
        let Ok(map) = (unsafe {
            memmap2::MmapOptions::new()
                .offset(at)
                .len(n as usize)
                .map(file)
        }) else {
            return total;
        };
        let mut flags = vec![0u8; n.div_ceil(page) as usize];
        // SAFETY: `flags` has one byte for each page of the mapping.
        let ok = unsafe {
            libc::mincore(
                map.as_ptr() as *mut libc::c_void,
                n as usize,
                flags.as_mut_ptr(),
            ) == 0
        };
        if !ok {
            return total;
        }
        total += flags.iter().filter(|&&b| b & 1 != 0).count() as u64 * page;
        at += n;
    }
    total.min(len.next_multiple_of(page))
}

#[cfg(not(unix))]
fn resident(_: &File) -> u64 {
    0
}

/// `posix_fadvise(DONTNEED)` over the whole of `file`.
#[cfg(target_os = "linux")]
pub fn drop_cached(file: &File) {
    use std::os::fd::AsRawFd;
    // SAFETY: advice on an open descriptor; the file's contents stay.
    unsafe {
        libc::posix_fadvise(file.as_raw_fd(), 0, 0, libc::POSIX_FADV_DONTNEED);
    }
}

#[cfg(not(target_os = "linux"))]
pub fn drop_cached(_: &File) {}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    #[test]
    fn a_written_file_is_resident_and_trimmed_once_synced() {
        // The package's directory, not /tmp: a tmpfs keeps its pages.
        let base = std::env::current_dir().unwrap();
        let dir = crate::ooc::spill::TempDir::new(&base).unwrap();
        let path = dir.path().join("f");
        let mut f = File::create(&path).unwrap();
        f.write_all(&vec![7u8; 8 << 20]).unwrap();
        f.sync_all().unwrap();
        let files = CachedFiles {
            files: Vec::new(),
            temp_base: Some(base),
        };
        assert_eq!(files.size(), 8 << 20);
        // Just written: (almost) all of it cached.
        assert!(
            files.resident_bytes() > 4 << 20,
            "{}",
            files.resident_bytes()
        );
        files.trim();
        assert!(
            files.resident_bytes() < 1 << 20,
            "{}",
            files.resident_bytes()
        );
    }
}
