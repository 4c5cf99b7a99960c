//! Past runs: the run directories under the daemon's output directory, their summaries,
//! and their files, served only from inside that directory.

use std::path::{Path, PathBuf};

use serde_json::{json, Value};

/// Run directories listed at most: a lab's runs folder grows for years.
const MAX_RUNS: usize = 200;
/// Files listed per run at most.
const MAX_FILES: usize = 200;

/// The runs under `root`, newest first, each with its summary's main figures and its
/// files (one level of subdirectories, where `hil report` puts plots).
pub fn list(root: &Path) -> Value {
    let Ok(rd) = std::fs::read_dir(root) else {
        return json!({"root": root.display().to_string(), "runs": [],
                      "error": format!("cannot read {}", root.display())});
    };
    let mut dirs: Vec<(std::time::SystemTime, PathBuf)> = rd
        .filter_map(|e| e.ok())
        .filter(|e| e.file_type().is_ok_and(|t| t.is_dir()))
        .filter(|e| safe_component(&e.file_name().to_string_lossy()))
        .map(|e| {
            let m = e
                .metadata()
                .and_then(|m| m.modified())
                .unwrap_or(std::time::UNIX_EPOCH);
            (m, e.path())
        })
        .collect();
    dirs.sort_by_key(|d| std::cmp::Reverse(d.0));
    let runs: Vec<Value> = dirs
        .into_iter()
        .take(MAX_RUNS)
        .map(|(_, d)| run_entry(&d))
        .collect();
    json!({"root": root.display().to_string(), "runs": runs})
}

fn run_entry(dir: &Path) -> Value {
    let name = dir
        .file_name()
        .unwrap_or_default()
        .to_string_lossy()
        .into_owned();
    let mut files = Vec::new();
    collect_files(dir, "", &mut files, 1);
    let summary: Option<Value> = std::fs::read_to_string(dir.join("summary.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    let s = summary.unwrap_or(Value::Null);
    json!({
        "name": name,
        "experiment": s["experiment"],
        "mode": s["mode"],
        "rate_hz": s["rate_hz"],
        "cycles_done": s["cycles_done"],
        "cycles_planned": s["cycles_planned"],
        "missed_samples": s["missed_samples"],
        "overruns": s["overruns"],
        "max_abs_error": s["tracking"]["max_abs_error"],
        "reference_is_drive": s["tracking"]["reference_is_drive"],
        "position_unit": position_unit(&s),
        "end": if s.is_null() { Value::Null } else { Value::String(describe_end(&s["end"])) },
        "fault": s["fault"],
        "files": files,
    })
}

/// The unit the run's I/O process declared for the position (µm when it declared none,
/// as before channels had units).
fn position_unit(s: &Value) -> String {
    s["io_channels"]
        .as_array()
        .and_then(|cs| {
            cs.iter()
                .find(|c| c["role"] == "position")
                .and_then(|c| c["unit"].as_str())
                .filter(|u| !u.is_empty())
        })
        .unwrap_or("µm")
        .to_owned()
}

fn collect_files(dir: &Path, prefix: &str, out: &mut Vec<Value>, depth: u32) {
    let Ok(rd) = std::fs::read_dir(dir) else {
        return;
    };
    let mut entries: Vec<_> = rd.filter_map(|e| e.ok()).collect();
    entries.sort_by_key(|e| e.file_name());
    for e in entries {
        if out.len() >= MAX_FILES {
            return;
        }
        let name = e.file_name().to_string_lossy().into_owned();
        if !safe_component(&name) {
            continue;
        }
        let rel = format!("{prefix}{name}");
        let Ok(t) = e.file_type() else { continue };
        if t.is_dir() && depth > 0 {
            collect_files(&e.path(), &format!("{rel}/"), out, depth - 1);
        } else if t.is_file() {
            let size = e.metadata().map(|m| m.len()).unwrap_or(0);
            out.push(json!({"path": rel, "size": size}));
        }
    }
}

/// A run's end in words: the daemon's own wording where the summary parses as its
/// reason, else the reason and detail as they are.
pub fn describe_end(end: &Value) -> String {
    match serde_json::from_value::<hil_daemon::cycle::EndReason>(end.clone()) {
        Ok(r) => r.describe(),
        Err(_) => match (end["reason"].as_str(), end["detail"].as_str()) {
            (Some(r), Some(d)) => format!("{r}: {d}"),
            (Some(r), None) => r.to_owned(),
            _ => end.to_string(),
        },
    }
}

/// One path component a run directory may contain and the console will serve: no
/// separators, no `..`, no hidden files.
fn safe_component(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 255
        && !s.starts_with('.')
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.' | '+' | ':'))
}

/// The file `rel` (`<run>/<file>` or `<run>/<dir>/<file>`) under `root`, or why it is
/// refused. The name is checked first, then the real path: a symbolic link in a run
/// directory that points outside the runs directory is refused too.
pub fn resolve(root: &Path, rel: &str) -> Result<PathBuf, String> {
    let parts: Vec<&str> = rel.split('/').collect();
    if parts.len() < 2 || parts.len() > 3 || !parts.iter().all(|p| safe_component(p)) {
        return Err(format!(
            "refused: {:?} is not a file of a run (RUN/FILE or RUN/DIR/FILE, names of \
             letters, digits, '-', '_', '.', not starting with '.')",
            rel.chars().take(80).collect::<String>()
        ));
    }
    let root = root
        .canonicalize()
        .map_err(|e| format!("the runs directory {} cannot be read: {e}", root.display()))?;
    let path = parts
        .iter()
        .fold(root.clone(), |p, c| p.join(c))
        .canonicalize()
        .map_err(|_| format!("no such file: {rel}"))?;
    if !path.starts_with(&root) || !path.is_file() {
        return Err(format!(
            "refused: {rel} is not a file inside the runs directory"
        ));
    }
    Ok(path)
}

/// The Content-Type for a served file.
pub fn content_type(path: &Path) -> &'static str {
    match path.extension().and_then(|e| e.to_str()).unwrap_or("") {
        "html" => "text/html; charset=utf-8",
        "json" => "application/json",
        "png" => "image/png",
        "svg" => "image/svg+xml",
        "csv" | "hgrm" | "txt" | "md" | "toml" => "text/plain; charset=utf-8",
        _ => "application/octet-stream",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tree() -> PathBuf {
        let root = std::env::temp_dir().join(format!("console-runs-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(root.join("runs/a-1/plots")).unwrap();
        std::fs::write(
            root.join("runs/a-1/summary.json"),
            r#"{"experiment":"a","end":{"reason":"stopped"}}"#,
        )
        .unwrap();
        std::fs::write(root.join("runs/a-1/plots/y.png"), b"png").unwrap();
        std::fs::write(root.join("secret.txt"), b"no").unwrap();
        std::os::unix::fs::symlink(root.join("secret.txt"), root.join("runs/a-1/link.txt"))
            .unwrap();
        root
    }

    #[test]
    fn serves_files_of_runs_and_nothing_else() {
        let root = tree();
        let runs = root.join("runs");
        assert!(resolve(&runs, "a-1/summary.json").is_ok());
        assert!(resolve(&runs, "a-1/plots/y.png").is_ok());
        for bad in [
            "../secret.txt",
            "a-1/../../secret.txt",
            "a-1/link.txt",
            "/etc/passwd",
            "a-1//summary.json",
            "a-1/.hidden",
            "a-1",
            "a-1/plots",
            "a-1\\..\\x",
            "%2e%2e/secret.txt",
        ] {
            let e = resolve(&runs, bad).expect_err(bad);
            assert!(e.contains("refused") || e.contains("no such"), "{bad}: {e}");
        }
        let l = list(&runs);
        assert_eq!(l["runs"][0]["name"], "a-1");
        assert_eq!(l["runs"][0]["end"], "stopped on request");
        let files: Vec<_> = l["runs"][0]["files"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| f["path"].as_str().unwrap().to_owned())
            .collect();
        assert!(files.contains(&"plots/y.png".to_owned()), "{files:?}");
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn a_runs_position_unit_comes_from_its_channels() {
        let s = serde_json::json!({"io_channels": [
            {"direction": "input", "role": "position", "unit": "m"},
            {"direction": "output", "role": "drive", "unit": "V"},
        ]});
        assert_eq!(position_unit(&s), "m");
        assert_eq!(position_unit(&serde_json::json!({})), "µm");
    }
}
