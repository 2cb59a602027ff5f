//! Files and directories to remove if the process is interrupted.
//!
//! Temporary outputs and spill directories remove themselves through their
//! own guards on every normal exit path, errors included. A signal (Ctrl-C,
//! SIGTERM) ends the process without running destructors, so while they
//! exist they are also registered here, and the CLI's signal handler calls
//! [`remove_all`] before it exits.

use std::path::PathBuf;
use std::sync::Mutex;

static REGISTRY: Mutex<Vec<(u64, PathBuf)>> = Mutex::new(Vec::new());
static NEXT: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// A registered path; dropping it unregisters the path (it does not remove
/// it: that is the owner's job).
#[derive(Debug)]
pub struct Registered(u64);

/// Registers `path` for removal on interruption.
pub fn register(path: PathBuf) -> Registered {
    let id = NEXT.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    if let Ok(mut r) = REGISTRY.lock() {
        r.push((id, path));
    }
    Registered(id)
}

impl Drop for Registered {
    fn drop(&mut self) {
        if let Ok(mut r) = REGISTRY.lock() {
            r.retain(|(id, _)| *id != self.0);
        }
    }
}

/// Removes every registered path (files and whole directories). For signal
/// handlers; safe to call more than once.
pub fn remove_all() {
    let paths: Vec<PathBuf> = match REGISTRY.lock() {
        Ok(mut r) => r.drain(..).map(|(_, p)| p).collect(),
        Err(_) => return,
    };
    for p in paths {
        if p.is_dir() {
            let _ = std::fs::remove_dir_all(&p);
        } else {
            let _ = std::fs::remove_file(&p);
        }
    }
}

/// Registered paths, for tests.
pub fn registered() -> Vec<PathBuf> {
    REGISTRY
        .lock()
        .map(|r| r.iter().map(|(_, p)| p.clone()).collect())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn registered_paths_are_removed_and_guards_unregister() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("a.tmp");
        let sub = dir.path().join("spill");
        std::fs::write(&file, b"x").unwrap();
        std::fs::create_dir(&sub).unwrap();
        std::fs::write(sub.join("b"), b"y").unwrap();
        let kept = dir.path().join("kept.tmp");
        std::fs::write(&kept, b"z").unwrap();
        let g1 = register(file.clone());
        let _g2 = register(sub.clone());
        {
            let _g3 = register(kept.clone());
        }
        assert!(!registered().contains(&kept));
        remove_all();
        assert!(!file.exists() && !sub.exists() && kept.exists());
        drop(g1);
    }
}
