//! Records `git describe` of the source tree, for the run manifest.
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let s = String::from_utf8(out.stdout).ok()?.trim().to_owned();
    (!s.is_empty()).then_some(s)
}

fn main() {
    let describe =
        git(&["describe", "--always", "--tags", "--dirty"]).unwrap_or_else(|| "unknown".into());
    println!("cargo:rustc-env=HIL_GIT_DESCRIBE={describe}");
    println!("cargo:rerun-if-changed=build.rs");
    // A new commit changes HEAD or the branch it points to; rebuild then, not on every edit.
    if let Some(head) = git(&["rev-parse", "--git-path", "HEAD"]) {
        println!("cargo:rerun-if-changed={head}");
    }
    if let Some(r) = git(&["symbolic-ref", "-q", "HEAD"]) {
        if let Some(p) = git(&["rev-parse", "--git-path", &r]) {
            println!("cargo:rerun-if-changed={p}");
        }
    }
}
