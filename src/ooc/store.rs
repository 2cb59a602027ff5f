//! Per-point arrays indexed by original point index, memory-mapped: either
//! anonymous (the in-memory mode) or backed by a file in the temp directory
//! (out of core), where their pages are the kernel's page cache, written back
//! and dropped under memory pressure instead of counting against the budget.

use crate::{Error, Result};
use memmap2::{MmapMut, MmapOptions, UncheckedAdvice};

use std::marker::PhantomData;
use std::path::Path;

/// Plain data that may live in a mapped array (no padding, any bits valid).
///
/// # Safety
/// Implementors must be `Copy`, without padding, valid for every bit pattern.
pub unsafe trait Plain: Copy + Send + Sync + 'static {}
unsafe impl Plain for u8 {}
unsafe impl Plain for u64 {}
unsafe impl Plain for [f64; 3] {}
unsafe impl Plain for [f64; 4] {}

/// Allocates the file's blocks now. A memory-mapped write to a block the
/// file system cannot allocate (a full disk) is not an error but a SIGBUS
/// that kills the process; reserving them first turns a full disk into an
/// ordinary `ENOSPC` error here, before anything is mapped.
fn reserve_blocks(f: &std::fs::File, len: u64) -> std::io::Result<()> {
    #[cfg(target_os = "linux")]
    {
        use std::os::fd::AsRawFd;
        let len =
            libc::off_t::try_from(len).map_err(|_| std::io::Error::other("file too large"))?;
        // SAFETY: a valid open file descriptor; posix_fallocate returns an
        // error number instead of setting errno.
        let rc = unsafe { libc::posix_fallocate(f.as_raw_fd(), 0, len) };
        match rc {
            0 => Ok(()),
            // File systems without fallocate support: nothing to reserve.
            libc::EOPNOTSUPP | libc::EINVAL => Ok(()),
            e => Err(std::io::Error::from_raw_os_error(e)),
        }
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = (f, len);
        Ok(())
    }
}

/// A fixed-length array of `T` in a memory map.
pub struct Store<T: Plain> {
    map: MmapMut,
    len: usize,
    /// The backing file, removed with the store (its blocks are temp disk).
    path: Option<std::path::PathBuf>,
    _t: PhantomData<T>,
}

impl<T: Plain> Drop for Store<T> {
    fn drop(&mut self) {
        if let Some(p) = &self.path {
            let _ = std::fs::remove_file(p);
        }
    }
}

impl<T: Plain> Store<T> {
    fn bytes(len: usize) -> usize {
        (len * std::mem::size_of::<T>()).max(1)
    }

    /// Zero-filled anonymous memory.
    pub fn anon(len: usize) -> Result<Store<T>> {
        let map = MmapOptions::new()
            .len(Self::bytes(len))
            .map_anon()
            .map_err(|e| Error::io("<anonymous map>", e))?;
        Ok(Store {
            map,
            len,
            path: None,
            _t: PhantomData,
        })
    }

    /// Zero-filled, backed by a new file at `path`.
    pub fn file(path: &Path, len: usize) -> Result<Store<T>> {
        let f = super::spill::create_temp_file(path)?;
        f.set_len(Self::bytes(len) as u64)
            .map_err(|e| Error::io(path, e))?;
        reserve_blocks(&f, Self::bytes(len) as u64).map_err(|e| Error::io(path, e))?;
        // SAFETY: the file is ours, in our private temp directory.
        let map = unsafe { MmapMut::map_mut(&f) }.map_err(|e| Error::io(path, e))?;
        Ok(Store {
            map,
            len,
            path: Some(path.to_path_buf()),
            _t: PhantomData,
        })
    }

    /// The elements.
    pub fn as_slice(&self) -> &[T] {
        // SAFETY: the map is at least len * size_of::<T>() bytes, page
        // aligned, and T is plain data.
        unsafe { std::slice::from_raw_parts(self.map.as_ptr() as *const T, self.len) }
    }

    /// The elements, writable.
    pub fn as_mut_slice(&mut self) -> &mut [T] {
        // SAFETY: as in `as_slice`, and we hold the only reference.
        unsafe { std::slice::from_raw_parts_mut(self.map.as_mut_ptr() as *mut T, self.len) }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the store is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Tells the kernel our mapping of the pages may be dropped for now:
    /// for a file-backed store they stay in the page cache (dirty ones are
    /// written back), reading them again is correct, only slower. A no-op
    /// for anonymous maps, whose pages would be lost.
    pub fn release(&self, file_backed: bool) {
        // (See also [`release_pages`], for a slice borrowed from a store.)
        if file_backed {
            let _ = self.map.flush_async();
            // SAFETY: on a shared file mapping MADV_DONTNEED unmaps the pages
            // from this process only; the data stays in the page cache/file.
            let _ = unsafe { self.map.unchecked_advise(UncheckedAdvice::DontNeed) };
        }
    }
}

/// [`Store::release`] for a slice of a file-backed store, while it is
/// borrowed: its whole pages are written back (asynchronously) and unmapped
/// from this process; they stay in the page cache and read back the same.
/// Only for slices of file-backed stores: on anonymous memory the pages
/// would be lost.
pub fn release_pages<T>(s: &[T]) {
    let page = 4096usize;
    let start = s.as_ptr() as usize;
    let end = start + std::mem::size_of_val(s);
    let (a, b) = (start.div_ceil(page) * page, end / page * page);
    if b <= a {
        return;
    }
    // SAFETY: [a, b) lies inside the slice's mapping (whole pages of it);
    // on a shared file mapping MS_ASYNC and MADV_DONTNEED keep the data.
    unsafe {
        libc::msync(a as *mut libc::c_void, b - a, libc::MS_ASYNC);
        libc::madvise(a as *mut libc::c_void, b - a, libc::MADV_DONTNEED);
    }
}
