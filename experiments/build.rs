//! Embeds the code version the result cache keys on: a SHA-256 over the sources that decide a
//! result's numbers (the env, agent and attack crates, the experiment cells) and the lock
//! file. Any change there invalidates cached results; editing a plot does not.

use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

const SOURCES: &[&str] = &[
    "../envs/src",
    "../agents/src",
    "../attacks/src",
    "src/cells.rs",
    "src/zoo.rs",
    "../Cargo.lock",
];

fn collect(path: &Path, out: &mut Vec<PathBuf>) {
    if path.is_dir() {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(path)
            .expect("readable source dir")
            .map(|e| e.expect("dir entry").path())
            .collect();
        entries.sort();
        for e in entries {
            collect(&e, out);
        }
    } else if path.is_file() {
        out.push(path.to_path_buf());
    }
}

fn main() {
    let mut files = Vec::new();
    for s in SOURCES {
        println!("cargo:rerun-if-changed={s}");
        collect(Path::new(s), &mut files);
    }
    let mut h = Sha256::new();
    for f in &files {
        h.update(f.to_string_lossy().as_bytes());
        h.update(std::fs::read(f).expect("readable source file"));
    }
    let hex: String = h.finalize().iter().map(|b| format!("{b:02x}")).collect();
    println!("cargo:rustc-env=FEINT_CODE_HASH={}", &hex[..16]);
}
