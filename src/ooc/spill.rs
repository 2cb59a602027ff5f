//! Spilling: a temp directory removed on drop, and keyed lists of blocks,
//! kept in memory or written as zstd-compressed (level 1) blocks to files in
//! that directory.

use crate::{Error, Result};
use std::fs::{File, OpenOptions};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

/// Creates (or empties) the read-write temp file `path`: spill files and
/// the maps the engine writes and reads back.
pub fn create_temp_file(path: &Path) -> Result<File> {
    OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(true)
        .open(path)
        .map_err(|e| Error::io(path, e))
}

/// A private directory for temp files, removed with everything in it when
/// dropped — on success, on error and on panic unwinding alike.
pub struct TempDir {
    path: PathBuf,
    _registered: crate::cleanup::Registered,
}

impl TempDir {
    /// Creates `msdenoise-<pid>-<n>` inside `base`.
    pub fn new(base: &Path) -> Result<TempDir> {
        static N: AtomicU64 = AtomicU64::new(0);
        let name = format!(
            "msdenoise-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        );
        let path = base.join(name);
        std::fs::create_dir_all(&path).map_err(|e| Error::io(&path, e))?;
        Ok(TempDir {
            _registered: crate::cleanup::register(path.clone()),
            path,
        })
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Bytes used by the files in the directory now.
    pub fn disk_usage(&self) -> u64 {
        std::fs::read_dir(&self.path)
            .map(|d| {
                d.filter_map(|e| e.ok())
                    .filter_map(|e| e.metadata().ok())
                    .map(|m| {
                        #[cfg(unix)]
                        {
                            use std::os::unix::fs::MetadataExt;
                            m.blocks() * 512
                        }
                        #[cfg(not(unix))]
                        m.len()
                    })
                    .sum()
            })
            .unwrap_or(0)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.path);
    }
}

/// The blocks' file goes with them: bins and region states leave the temp
/// directory as soon as the run is done with them, not at its end.
impl Drop for Blocks {
    fn drop(&mut self) {
        if let Some(p) = &self.path {
            drop(self.file.take());
            let _ = std::fs::remove_file(p);
        }
    }
}

/// Where one list's blocks live.
enum Slot {
    Memory(Vec<Vec<u8>>),
    /// (offset, compressed length, raw length) of each block in the file.
    File(Vec<(u64, u64, u64)>),
}

/// Buffers [`Blocks::read_first_into`] reuses from read to read.
#[derive(Default)]
pub struct ReadBuffers {
    packed: Vec<u8>,
    /// The block last read.
    pub raw: Vec<u8>,
}

/// Keyed lists of byte blocks: appended to, read back whole, in order.
/// With a directory, all lists share one file of zstd frames (level 1; one
/// file, so thousands of tiles need no thousands of open files), with an
/// index of each list's frames in memory.
pub struct Blocks {
    path: Option<PathBuf>,
    file: Option<File>,
    end: Mutex<u64>,
    slots: Vec<Mutex<Slot>>,
    level: i32,
    /// Raw and stored bytes written.
    pub raw_bytes: AtomicU64,
    pub stored_bytes: AtomicU64,
}

impl Blocks {
    /// `keys` lists, in memory (`dir = None`) or in the file `dir/name`.
    pub fn new(dir: Option<&Path>, name: &str, keys: usize) -> Result<Blocks> {
        let path = dir.map(|d| d.join(name));
        let file = match &path {
            Some(p) => Some(create_temp_file(p)?),
            None => None,
        };
        let mut b = Blocks {
            path,
            file,
            end: Mutex::new(0),
            slots: Vec::new(),
            level: 1,
            raw_bytes: AtomicU64::new(0),
            stored_bytes: AtomicU64::new(0),
        };
        for _ in 0..keys {
            b.add_key();
        }
        Ok(b)
    }

    /// The zstd level (default 1; negative levels are faster still).
    pub fn with_level(mut self, level: i32) -> Blocks {
        self.level = level;
        self
    }

    /// Number of lists.
    pub fn keys(&self) -> usize {
        self.slots.len()
    }

    /// Adds a list; returns its key.
    pub fn add_key(&mut self) -> usize {
        self.slots.push(Mutex::new(if self.file.is_some() {
            Slot::File(Vec::new())
        } else {
            Slot::Memory(Vec::new())
        }));
        self.slots.len() - 1
    }

    fn err(&self, e: std::io::Error) -> Error {
        Error::io(self.path.clone().unwrap_or_default(), e)
    }

    /// Appends a block to list `key`.
    pub fn append(&self, key: usize, block: Vec<u8>) -> Result<()> {
        self.raw_bytes
            .fetch_add(block.len() as u64, Ordering::Relaxed);
        let Some(file) = &self.file else {
            self.stored_bytes
                .fetch_add(block.len() as u64, Ordering::Relaxed);
            let mut slot = self.slots[key].lock().unwrap_or_else(|p| p.into_inner());
            if let Slot::Memory(v) = &mut *slot {
                v.push(block);
            }
            return Ok(());
        };
        let packed = zstd::bulk::compress(&block, self.level).map_err(|e| self.err(e))?;
        self.write_packed(file, key, &packed, block.len())
    }

    /// Appends a copy of `block` to list `key`, compressing it into
    /// `scratch` (its memory reused from call to call).
    pub fn append_from(&self, key: usize, block: &[u8], scratch: &mut Vec<u8>) -> Result<()> {
        let Some(file) = &self.file else {
            return self.append(key, block.to_vec());
        };
        self.raw_bytes
            .fetch_add(block.len() as u64, Ordering::Relaxed);
        scratch.clear();
        scratch.reserve(zstd::zstd_safe::compress_bound(block.len()));
        zstd::bulk::Compressor::new(self.level)
            .and_then(|mut c| c.compress_to_buffer(block, scratch))
            .map_err(|e| self.err(e))?;
        self.write_packed(file, key, scratch, block.len())
    }

    /// Writes a compressed block of `raw` bytes at the file's end and
    /// indexes it under `key`.
    fn write_packed(&self, file: &File, key: usize, packed: &[u8], raw: usize) -> Result<()> {
        let at = {
            let mut end = self.end.lock().unwrap_or_else(|p| p.into_inner());
            let at = *end;
            *end += packed.len() as u64;
            at
        };
        write_at(file, packed, at).map_err(|e| self.err(e))?;
        self.stored_bytes
            .fetch_add(packed.len() as u64, Ordering::Relaxed);
        let mut slot = self.slots[key].lock().unwrap_or_else(|p| p.into_inner());
        if let Slot::File(index) = &mut *slot {
            index.push((at, packed.len() as u64, raw as u64));
        }
        Ok(())
    }

    /// The blocks of list `key`, in the order appended.
    pub fn read(&self, key: usize) -> Result<Vec<Vec<u8>>> {
        let slot = self.slots[key].lock().unwrap_or_else(|p| p.into_inner());
        match (&*slot, &self.file) {
            (Slot::Memory(v), _) => Ok(v.clone()),
            (Slot::File(index), Some(file)) => {
                let mut out = Vec::with_capacity(index.len());
                let mut bufs = ReadBuffers::default();
                for &frame in index.iter() {
                    self.unpack_into(file, frame, &mut bufs)?;
                    out.push(std::mem::take(&mut bufs.raw));
                }
                Ok(out)
            }
            (Slot::File(_), None) => Ok(Vec::new()),
        }
    }

    /// The first block of list `key` into `bufs.raw`, reusing the buffers'
    /// memory; `false` if the list is empty. A sweep reads every region's
    /// state (about 100 MB each at k = 128): fresh buffers of that size are
    /// fresh pages, faulted in and zeroed every time.
    pub fn read_first_into(&self, key: usize, bufs: &mut ReadBuffers) -> Result<bool> {
        let slot = self.slots[key].lock().unwrap_or_else(|p| p.into_inner());
        bufs.raw.clear();
        match (&*slot, &self.file) {
            (Slot::Memory(v), _) => match v.first() {
                Some(b) => bufs.raw.extend_from_slice(b),
                None => return Ok(false),
            },
            (Slot::File(index), Some(file)) => {
                let Some(&frame) = index.first() else {
                    return Ok(false);
                };
                self.unpack_into(file, frame, bufs)?;
            }
            (Slot::File(_), None) => return Ok(false),
        }
        Ok(true)
    }

    /// The block of one indexed frame `(offset, compressed length, raw
    /// length)` into `bufs.raw`, reusing the buffers' memory.
    fn unpack_into(
        &self,
        file: &File,
        (at, len, raw): (u64, u64, u64),
        bufs: &mut ReadBuffers,
    ) -> Result<()> {
        bufs.packed.resize(len as usize, 0);
        read_at(file, &mut bufs.packed, at).map_err(|e| self.err(e))?;
        bufs.raw.clear();
        bufs.raw.reserve(raw as usize);
        let n = zstd::bulk::Decompressor::new()
            .and_then(|mut d| d.decompress_to_buffer(&bufs.packed, &mut bufs.raw))
            .map_err(|e| self.err(e))?;
        if n != raw as usize {
            return Err(self.err(std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                "a spilled block is shorter than it was written",
            )));
        }
        Ok(())
    }

    /// Calls `f` on each block of list `key` in order, one in memory at a time.
    pub fn for_each_block(&self, key: usize, mut f: impl FnMut(&[u8]) -> Result<()>) -> Result<()> {
        let index = {
            let slot = self.slots[key].lock().unwrap_or_else(|p| p.into_inner());
            match &*slot {
                Slot::Memory(v) => {
                    for b in v {
                        f(b)?;
                    }
                    return Ok(());
                }
                Slot::File(index) => index.clone(),
            }
        };
        let Some(file) = &self.file else {
            return Ok(());
        };
        let mut bufs = ReadBuffers::default();
        for frame in index {
            self.unpack_into(file, frame, &mut bufs)?;
            f(&bufs.raw)?;
        }
        Ok(())
    }

    /// Forgets list `key`'s blocks (their bytes stay in the file until it goes).
    pub fn clear(&self, key: usize) -> Result<()> {
        let mut slot = self.slots[key].lock().unwrap_or_else(|p| p.into_inner());
        match &mut *slot {
            Slot::Memory(v) => v.clear(),
            Slot::File(index) => index.clear(),
        }
        Ok(())
    }
}

#[cfg(unix)]
fn write_at(f: &File, buf: &[u8], at: u64) -> std::io::Result<()> {
    use std::os::unix::fs::FileExt;
    f.write_all_at(buf, at)
}

#[cfg(unix)]
fn read_at(f: &File, buf: &mut [u8], at: u64) -> std::io::Result<()> {
    use std::os::unix::fs::FileExt;
    f.read_exact_at(buf, at)
}

#[cfg(not(unix))]
fn write_at(f: &File, buf: &[u8], at: u64) -> std::io::Result<()> {
    use std::os::windows::fs::FileExt;
    let mut done = 0;
    while done < buf.len() {
        done += f.seek_write(&buf[done..], at + done as u64)?;
    }
    Ok(())
}

#[cfg(not(unix))]
fn read_at(f: &File, buf: &mut [u8], at: u64) -> std::io::Result<()> {
    use std::os::windows::fs::FileExt;
    let mut done = 0;
    while done < buf.len() {
        let n = f.seek_read(&mut buf[done..], at + done as u64)?;
        if n == 0 {
            return Err(std::io::ErrorKind::UnexpectedEof.into());
        }
        done += n;
    }
    Ok(())
}

/// Little-endian encoding helpers for blocks.
pub mod codec {
    /// Appends `v` as little-endian bytes.
    #[inline]
    pub fn put_u64(out: &mut Vec<u8>, v: u64) {
        out.extend_from_slice(&v.to_le_bytes());
    }
    #[inline]
    pub fn put_f64(out: &mut Vec<u8>, v: f64) {
        out.extend_from_slice(&v.to_bits().to_le_bytes());
    }
    #[inline]
    pub fn put_u32(out: &mut Vec<u8>, v: u32) {
        out.extend_from_slice(&v.to_le_bytes());
    }

    /// A cursor over a block.
    pub struct Reader<'a> {
        pub buf: &'a [u8],
        pub at: usize,
    }

    impl<'a> Reader<'a> {
        pub fn new(buf: &'a [u8]) -> Reader<'a> {
            Reader { buf, at: 0 }
        }
        pub fn done(&self) -> bool {
            self.at >= self.buf.len()
        }
        #[inline]
        pub fn u64(&mut self) -> u64 {
            let v = u64::from_le_bytes(self.buf[self.at..self.at + 8].try_into().unwrap_or([0; 8]));
            self.at += 8;
            v
        }
        #[inline]
        pub fn f64(&mut self) -> f64 {
            f64::from_bits(self.u64())
        }
        #[inline]
        pub fn u32(&mut self) -> u32 {
            let v = u32::from_le_bytes(self.buf[self.at..self.at + 4].try_into().unwrap_or([0; 4]));
            self.at += 4;
            v
        }
    }
}
