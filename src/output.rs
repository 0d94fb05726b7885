//! Writing files the user asked for: every output goes through here, so every command behaves
//! the same. Paths are checked before any work ([`check_writable`]), and files are written
//! through a temporary sibling and a rename ([`write_atomic`]), so a failed or interrupted run
//! never leaves a partial file at the path the user named.

use crate::error::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The directory a file at `path` goes into (`.` for a bare file name).
fn parent_dir(path: &Path) -> &Path {
    path.parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// Checks, before any work, that a file can be written at `path`: it is not a directory and
/// its directory exists and is writable (a probe file is created and removed beside it).
pub fn check_writable(path: &Path) -> Result<()> {
    let err = |msg: String| Error::Output {
        path: path.to_path_buf(),
        msg,
    };
    if path.is_dir() {
        return Err(err("is a directory".into()));
    }
    let dir = parent_dir(path);
    if !dir.is_dir() {
        return Err(err(format!("directory {} does not exist", dir.display())));
    }
    let probe: PathBuf = dir.join(format!(".miprad-probe-{}", std::process::id()));
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .map_err(|e| err(format!("cannot write to {}: {e}", dir.display())))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Writes `bytes` to `path` through a temporary sibling and a rename, so no partial file is
/// ever left at `path`.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = parent_dir(path).join(format!(".{name}.tmp{}", std::process::id()));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(|e| Error::Io {
        path: path.to_path_buf(),
        source: e,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("miprad-output-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn checks_refuse_directories_and_missing_parents_and_leave_nothing() {
        let d = temp_dir("check");
        assert!(check_writable(&d.join("a.json")).is_ok());
        assert!(matches!(check_writable(&d), Err(Error::Output { .. })));
        let missing = d.join("no/such/dir/a.json");
        let e = check_writable(&missing).unwrap_err().to_string();
        assert!(e.contains("does not exist"), "{e}");
        assert_eq!(
            std::fs::read_dir(&d).unwrap().count(),
            0,
            "probe left behind"
        );
    }

    #[test]
    fn atomic_write_replaces_whole_files_and_failure_leaves_none() {
        let d = temp_dir("atomic");
        let p = d.join("x.bin");
        write_atomic(&p, b"first").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        // Into a directory that does not exist: an Io error naming the path, no file anywhere.
        let q = d.join("missing/x.bin");
        match write_atomic(&q, b"x") {
            Err(Error::Io { path, .. }) => assert_eq!(path, q),
            other => panic!("expected an Io error, got {other:?}"),
        }
        let names: Vec<_> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("x.bin")]);
    }
}
