//! Spilling: a temp directory removed on drop, and keyed lists of blocks,
//! kept in memory or written as zstd-compressed (level 1) blocks to files in
//! that directory.

use crate::{Error, Result};
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

/// A private directory for temp files, removed with everything in it when
/// dropped — on success, on error and on panic unwinding alike.
pub struct TempDir {
    path: PathBuf,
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
        Ok(TempDir { path })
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

/// Where one list's blocks live.
enum Slot {
    Memory(Vec<Vec<u8>>),
    /// (offset, compressed length, raw length) of each block in the file.
    File(Vec<(u64, u64, u64)>),
}

/// Keyed lists of byte blocks: appended to, read back whole, in order.
/// With a directory, every list is one file of zstd frames.
pub struct Blocks {
    dir: Option<PathBuf>,
    name: &'static str,
    slots: Vec<Mutex<(Slot, Option<File>)>>,
    /// Raw and stored bytes written.
    pub raw_bytes: AtomicU64,
    pub stored_bytes: AtomicU64,
}

impl Blocks {
    /// `keys` lists, in memory (`dir = None`) or in files `dir/name-<key>`.
    pub fn new(dir: Option<&Path>, name: &'static str, keys: usize) -> Blocks {
        let slots = (0..keys)
            .map(|_| {
                Mutex::new((
                    if dir.is_some() {
                        Slot::File(Vec::new())
                    } else {
                        Slot::Memory(Vec::new())
                    },
                    None,
                ))
            })
            .collect();
        Blocks {
            dir: dir.map(Path::to_path_buf),
            name,
            slots,
            raw_bytes: AtomicU64::new(0),
            stored_bytes: AtomicU64::new(0),
        }
    }

    /// Number of lists.
    pub fn keys(&self) -> usize {
        self.slots.len()
    }

    /// Adds a list; returns its key.
    pub fn add_key(&mut self) -> usize {
        self.slots.push(Mutex::new((
            if self.dir.is_some() {
                Slot::File(Vec::new())
            } else {
                Slot::Memory(Vec::new())
            },
            None,
        )));
        self.slots.len() - 1
    }

    fn path(&self, key: usize) -> PathBuf {
        self.dir
            .as_ref()
            .map(|d| d.join(format!("{}-{key}", self.name)))
            .unwrap_or_default()
    }

    /// Appends a block to list `key`.
    pub fn append(&self, key: usize, block: Vec<u8>) -> Result<()> {
        self.raw_bytes
            .fetch_add(block.len() as u64, Ordering::Relaxed);
        let mut guard = self.slots[key].lock().unwrap_or_else(|p| p.into_inner());
        let (slot, file) = &mut *guard;
        match slot {
            Slot::Memory(v) => {
                self.stored_bytes
                    .fetch_add(block.len() as u64, Ordering::Relaxed);
                v.push(block);
            }
            Slot::File(index) => {
                let path = self.path(key);
                let packed = zstd::bulk::compress(&block, 1).map_err(|e| Error::io(&path, e))?;
                if file.is_none() {
                    *file = Some(
                        OpenOptions::new()
                            .read(true)
                            .write(true)
                            .create(true)
                            .truncate(true)
                            .open(&path)
                            .map_err(|e| Error::io(&path, e))?,
                    );
                }
                let f = file.as_mut().expect("opened above");
                let at = f.seek(SeekFrom::End(0)).map_err(|e| Error::io(&path, e))?;
                f.write_all(&packed).map_err(|e| Error::io(&path, e))?;
                self.stored_bytes
                    .fetch_add(packed.len() as u64, Ordering::Relaxed);
                index.push((at, packed.len() as u64, block.len() as u64));
            }
        }
        Ok(())
    }

    /// The blocks of list `key`, in the order appended.
    pub fn read(&self, key: usize) -> Result<Vec<Vec<u8>>> {
        let mut guard = self.slots[key].lock().unwrap_or_else(|p| p.into_inner());
        let (slot, file) = &mut *guard;
        match slot {
            Slot::Memory(v) => Ok(v.clone()),
            Slot::File(index) => {
                let path = self.path(key);
                let Some(f) = file.as_mut() else {
                    return Ok(Vec::new());
                };
                let mut out = Vec::with_capacity(index.len());
                for &(at, len, raw) in index.iter() {
                    let mut buf = vec![0u8; len as usize];
                    f.seek(SeekFrom::Start(at))
                        .map_err(|e| Error::io(&path, e))?;
                    f.read_exact(&mut buf).map_err(|e| Error::io(&path, e))?;
                    out.push(
                        zstd::bulk::decompress(&buf, raw as usize)
                            .map_err(|e| Error::io(&path, e))?,
                    );
                }
                Ok(out)
            }
        }
    }

    /// Drops list `key`'s blocks (its file is truncated).
    pub fn clear(&self, key: usize) -> Result<()> {
        let mut guard = self.slots[key].lock().unwrap_or_else(|p| p.into_inner());
        let (slot, file) = &mut *guard;
        match slot {
            Slot::Memory(v) => v.clear(),
            Slot::File(index) => {
                index.clear();
                if let Some(f) = file.as_mut() {
                    f.set_len(0).map_err(|e| Error::io(self.path(key), e))?;
                }
            }
        }
        Ok(())
    }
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
