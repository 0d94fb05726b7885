//! Paths the tests read and write: the shipped Cornell box, fresh temporary directories and
//! what is in them.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The path of the shipped Cornell box, `scenes/cornell/cornell.obj`.
pub fn cornell() -> String {
    concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/cornell/cornell.obj").to_string()
}

/// A fresh, empty directory under the system temp dir, its own for every call:
/// `miprad-<test file>-<process>-<count>-<name>` (`name` last, so its ending stays the
/// directory's).
pub fn temp_dir(name: &str) -> PathBuf {
    static COUNT: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "miprad-{}-{}-{}-{name}",
        env!("CARGO_CRATE_NAME"),
        std::process::id(),
        COUNT.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// The names of the files in `dir`, sorted.
pub fn files_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .expect("readable dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}
