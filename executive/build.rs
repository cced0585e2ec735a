//! Records the commit the `pace` binary is built from (`PACE_COMMIT`), for the episode
//! records of `pace eval`. `+dirty` means tracked files differed from it at build time.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

fn main() {
    let commit = git(&["rev-parse", "--short=12", "HEAD"]).unwrap_or_else(|| "unknown".into());
    let dirty = match git(&["status", "--porcelain", "--untracked-files=no"]) {
        Some(s) if !s.is_empty() => "+dirty",
        _ => "",
    };
    println!("cargo:rustc-env=PACE_COMMIT={commit}{dirty}");
    // Rebuild the stamp when HEAD or a branch moves (and when this script changes).
    println!("cargo:rerun-if-changed=build.rs");
    for dir in [
        git(&["rev-parse", "--git-dir"]),
        git(&["rev-parse", "--git-common-dir"]),
    ]
    .into_iter()
    .flatten()
    {
        for f in ["HEAD", "refs/heads", "packed-refs", "index"] {
            let p = std::path::Path::new(&dir).join(f);
            if p.exists() {
                println!("cargo:rerun-if-changed={}", p.display());
            }
        }
    }
}
