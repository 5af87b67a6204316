//! Atomic file writes: every file the trainer produces (models, demonstrations, logs, configs, plots,
//! checkpoints, keys) is written to a temporary sibling, flushed to disk, renamed over the target, and
//! the directory is flushed too, so that a crash, a power loss or a full disk never leaves a
//! half-written file behind and a completed write survives power loss (the rename itself is only
//! durable once the directory is synced).
//!
//! Temporaries are named `.<name>.tmp-<pid>-<n>`. A run that is killed between creating and renaming
//! one leaves it behind; the next write of the same target removes those whose process no longer runs.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// A file could not be written.
#[derive(Debug, thiserror::Error)]
#[error("cannot write '{}': {source}", path.display())]
pub struct WriteError {
    /// The file.
    pub path: PathBuf,
    /// The cause.
    #[source]
    pub source: std::io::Error,
}

fn dir_and_name(path: &Path) -> (PathBuf, String) {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    (dir, name)
}

/// Flushes a directory's entries (a completed rename in it) to disk.
pub fn sync_dir(dir: &Path) -> std::io::Result<()> {
    std::fs::File::open(dir)?.sync_all()
}

/// Whether process `pid` is running (Linux: `/proc/<pid>` exists; elsewhere every process counts as
/// running, so nothing is ever removed that might be in use).
fn process_alive(pid: u32) -> bool {
    if !Path::new("/proc/self").exists() {
        return true;
    }
    Path::new(&format!("/proc/{pid}")).exists()
}

/// Removes stale temporaries `.<name>.tmp-<pid>-<n>` of `path` left by processes that no longer run.
/// Returns how many were removed. Temporaries of running processes (this one included) are kept.
pub fn clean_stale_temporaries(path: &Path) -> usize {
    let (dir, name) = dir_and_name(path);
    let prefix = format!(".{name}.tmp-");
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return 0;
    };
    let mut removed = 0;
    for e in entries.flatten() {
        let file = e.file_name();
        let Some(rest) = file.to_str().and_then(|f| f.strip_prefix(&prefix)) else {
            continue;
        };
        let Some((pid, n)) = rest.split_once('-') else {
            continue;
        };
        let (Ok(pid), true) = (
            pid.parse::<u32>(),
            !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()),
        ) else {
            continue;
        };
        if pid != std::process::id()
            && !process_alive(pid)
            && std::fs::remove_file(e.path()).is_ok()
        {
            removed += 1;
        }
    }
    removed
}

/// A written, flushed temporary beside its target, not yet renamed (see [`write_atomic_group`]).
struct Staged {
    tmp: PathBuf,
    path: PathBuf,
}

fn stage(path: &Path, bytes: &[u8], mode: Option<u32>) -> Result<Staged, WriteError> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let err = |source| WriteError {
        path: path.to_path_buf(),
        source,
    };
    clean_stale_temporaries(path);
    let (dir, name) = dir_and_name(path);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let tmp = dir.join(format!(".{name}.tmp-{}-{n}", std::process::id()));
    let result = (|| {
        let mut options = std::fs::OpenOptions::new();
        options.write(true).create_new(true);
        #[cfg(unix)]
        if let Some(mode) = mode {
            use std::os::unix::fs::OpenOptionsExt;
            options.mode(mode);
        }
        #[cfg(not(unix))]
        let _ = mode;
        let mut f = options.open(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })();
    match result {
        Ok(()) => Ok(Staged {
            tmp,
            path: path.to_path_buf(),
        }),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(err(e))
        }
    }
}

/// Writes `bytes` to `path` atomically: a temporary file beside it (unique per process and call, so
/// parallel writers never share one), flushed, renamed over `path`, and the directory flushed. On
/// failure the temporary file is removed and `path` is untouched. Stale temporaries of `path` from
/// killed runs are removed first.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    write_atomic_group(&[(path, bytes)])
}

/// [`write_atomic`] for a file created with permissions `mode` (Unix; e.g. `0o600` for a secret key).
/// The mode is set when the temporary is created, so the content is never readable by others.
pub fn write_atomic_mode(path: &Path, bytes: &[u8], mode: u32) -> Result<(), WriteError> {
    let s = stage(path, bytes, Some(mode))?;
    commit(&[s])
}

/// Writes several files so that each is replaced atomically and all of their contents are on disk
/// before the first is replaced: every temporary is written and flushed, then they are renamed **in
/// the given order**, then each directory is flushed. If staging any file fails, nothing is replaced.
/// A reader that opens the files while the renames happen can see the first ones new and the last ones
/// old; put last the file that says which others belong together (e.g. a manifest), see
/// [`crate::export::write`].
pub fn write_atomic_group(files: &[(&Path, &[u8])]) -> Result<(), WriteError> {
    let mut staged = Vec::new();
    for (path, bytes) in files {
        match stage(path, bytes, None) {
            Ok(s) => staged.push(s),
            Err(e) => {
                for s in &staged {
                    let _ = std::fs::remove_file(&s.tmp);
                }
                return Err(e);
            }
        }
    }
    commit(&staged)
}

fn commit(staged: &[Staged]) -> Result<(), WriteError> {
    for (k, s) in staged.iter().enumerate() {
        if let Err(source) = std::fs::rename(&s.tmp, &s.path) {
            for later in &staged[k..] {
                let _ = std::fs::remove_file(&later.tmp);
            }
            return Err(WriteError {
                path: s.path.clone(),
                source,
            });
        }
    }
    let mut dirs: Vec<PathBuf> = staged.iter().map(|s| dir_and_name(&s.path).0).collect();
    dirs.dedup();
    for (d, s) in dirs.iter().zip(staged) {
        sync_dir(d).map_err(|source| WriteError {
            path: s.path.clone(),
            source,
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn replaces_whole_files_and_leaves_nothing_on_failure() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.txt");
        write_atomic(&p, b"first").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        let err = write_atomic(&dir.path().join("missing/a.txt"), b"x").unwrap_err();
        assert!(
            err.to_string().starts_with("cannot write '") && err.to_string().contains("missing")
        );
        assert_eq!(names(dir.path()), vec!["a.txt"]);
    }

    #[test]
    fn stale_temporaries_of_dead_processes_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("latest");
        // A pid that cannot be running (above the kernel's pid_max of 2^22), this process's own, and
        // another target's temporary.
        let dead = dir.path().join(".latest.tmp-4999999-3");
        let own = dir
            .path()
            .join(format!(".latest.tmp-{}-999", std::process::id()));
        let other = dir.path().join(".other.tmp-4999999-1");
        let not_ours = dir.path().join(".latest.tmp-notapid");
        for f in [&dead, &own, &other, &not_ours] {
            std::fs::write(f, b"partial").unwrap();
        }
        write_atomic(&p, b"ckpt-7").unwrap();
        let mut want = vec![
            ".latest.tmp-notapid".to_string(),
            own.file_name().unwrap().to_string_lossy().into_owned(),
            ".other.tmp-4999999-1".into(),
            "latest".into(),
        ];
        want.sort();
        assert_eq!(names(dir.path()), want);
        assert_eq!(clean_stale_temporaries(&dir.path().join("other")), 1);
    }

    #[cfg(unix)]
    #[test]
    fn a_mode_is_set_from_the_start() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("secret");
        write_atomic_mode(&p, b"k", 0o600).unwrap();
        assert_eq!(
            std::fs::metadata(&p).unwrap().permissions().mode() & 0o777,
            0o600
        );
    }

    #[test]
    fn a_group_is_staged_before_anything_is_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        write_atomic_group(&[(&a, b"a1"), (&b, b"b1")]).unwrap();
        // The second file cannot be staged: the first is not replaced either.
        let bad = dir.path().join("missing/b");
        assert!(write_atomic_group(&[(&a, b"a2"), (&bad, b"b2")]).is_err());
        assert_eq!(std::fs::read(&a).unwrap(), b"a1");
        assert_eq!(names(dir.path()), vec!["a", "b"]);
    }
}
