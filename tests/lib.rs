//! Shared helpers for the cross-crate integration tests; the tests themselves are the
//! `[[test]]` targets listed in this crate's Cargo.toml.
//!
//! What several of them set up the same way lives here, in the modules below (files in
//! `tests/support/`), so that a test file holds what it checks.

#![deny(missing_docs)]

#[path = "support/candump.rs"]
pub mod candump;
#[path = "support/rig.rs"]
pub mod rig;
#[path = "support/vcan.rs"]
pub mod vcan;

/// The workspace root, for test fixtures that live beside the crates.
pub fn workspace_root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ sits in the workspace root")
        .to_path_buf()
}

/// The folder of the opendbc DBC corpus: `$OPENDBC_DIR`, or the one that
/// `tests/python/setup` recorded in `.venv/opendbc-dir.txt`.
///
/// Panics with instructions when neither exists: a corpus test must fail, not skip,
/// when its corpus is missing.
pub fn opendbc_dir() -> std::path::PathBuf {
    if let Ok(dir) = std::env::var("OPENDBC_DIR") {
        return dir.into();
    }
    let note = workspace_root().join(".venv/opendbc-dir.txt");
    match std::fs::read_to_string(&note) {
        Ok(dir) => dir.trim().into(),
        Err(_) => panic!(
            "no opendbc corpus: run `bash tests/python/setup` first (tests/run-all does), \
             or set OPENDBC_DIR"
        ),
    }
}

/// Every `.dbc` file below the opendbc corpus folder, sorted by path.
pub fn opendbc_files() -> Vec<std::path::PathBuf> {
    fn walk(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else {
            return;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                walk(&path, out);
            } else if path.extension().is_some_and(|e| e == "dbc") {
                out.push(path);
            }
        }
    }
    let mut out = Vec::new();
    walk(&opendbc_dir(), &mut out);
    out.sort();
    assert!(
        !out.is_empty(),
        "the opendbc corpus folder holds no .dbc files"
    );
    out
}
