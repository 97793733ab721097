//! Removing what a run left in shared memory and under the iceoryx2 root, by the run's prefix.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use iceoryx2::config::Config;

/// Where POSIX shared memory objects appear on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// iceoryx2's root directory (`/tmp/iceoryx2` on Linux).
pub fn iceoryx_root() -> PathBuf {
    PathBuf::from(Config::default().global.root_path().to_string())
}

/// Every entry in [`SHM_DIR`] and (recursively) under the iceoryx2 root whose name contains
/// `prefix`, sorted.
pub fn prefixed_entries(prefix: &str) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for dir in [PathBuf::from(SHM_DIR), iceoryx_root()] {
        walk(&dir, &mut |path| {
            if path
                .file_name()
                .is_some_and(|n| n.to_string_lossy().contains(prefix))
            {
                found.push(path.to_path_buf());
            }
        });
    }
    found.sort();
    found
}

/// Removes every entry [`prefixed_entries`] lists, and the directories under the iceoryx2
/// root that held only such entries; returns what was removed. Call it once every process of
/// the run has ended: iceoryx2 removes a node's own resources when the node drops, but the
/// prefix's global management segment outlives the last node.
pub fn remove_prefixed_entries(prefix: &str) -> Vec<PathBuf> {
    remove_entries(prefix)
}

/// Makes every shared-memory file of run `prefix` in [`SHM_DIR`] owner-only (0600). iceoryx2
/// 0.10 creates its per-prefix node-management segment (`..._node..global_mgmt`, 16 bytes)
/// 0666, the others 0600; the launcher calls this once its own node exists, before any stage
/// starts (the stages run as the same user and open it as before). Returns the files changed.
pub fn restrict_shm(prefix: &str) -> Vec<PathBuf> {
    use std::os::unix::fs::PermissionsExt;
    let mut changed = Vec::new();
    let Ok(entries) = fs::read_dir(SHM_DIR) else {
        return changed;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let ours = entry.file_name().to_string_lossy().starts_with(prefix);
        let loose = entry
            .metadata()
            .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o077 != 0);
        if ours && loose && fs::set_permissions(&path, fs::Permissions::from_mode(0o600)).is_ok() {
            changed.push(path);
        }
    }
    changed
}

fn remove_entries(prefix: &str) -> Vec<PathBuf> {
    let entries = prefixed_entries(prefix);
    let mut removed = Vec::new();
    let mut parents = BTreeSet::new();
    for path in entries {
        let result = if path.is_dir() {
            fs::remove_dir_all(&path)
        } else {
            fs::remove_file(&path)
        };
        match result {
            Ok(()) => {
                if let Some(parent) = path.parent() {
                    parents.insert(parent.to_path_buf());
                }
                removed.push(path);
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(_) => {}
        }
    }
    // A node's directory (named by its id, without the prefix) that is now empty.
    let root = iceoryx_root();
    let keep = [
        root.clone(),
        root.join("nodes"),
        root.join("services"),
        PathBuf::from(SHM_DIR),
    ];
    for dir in parents {
        if dir.starts_with(&root) && !keep.contains(&dir) && fs::remove_dir(&dir).is_ok() {
            removed.push(dir);
        }
    }
    removed
}

/// Calls `visit` on every entry under `dir`, recursively (a missing `dir` visits nothing).
pub fn walk(dir: &Path, visit: &mut dyn FnMut(&Path)) {
    let Ok(entries) = fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let path = entry.path();
        visit(&path);
        if entry.file_type().is_ok_and(|t| t.is_dir()) {
            walk(&path, visit);
        }
    }
}
