//! The fault matrix in `docs/fault-matrix.md` is made by the test suite: every test that
//! injects a fault writes its row (see `hil_tests::fault_matrix_row`), and this test,
//! which runs after them, assembles the rows. With `HIL_WRITE_DOCS=1` it writes the file;
//! otherwise it checks that the committed file lists every fault the suite produced.
use std::collections::BTreeMap;
use std::path::PathBuf;

use hil_tests::*;

const FIELDS: [&str; 5] = [
    "fault",
    "injected",
    "outcome",
    "time_to_safe",
    "records_lost",
];

fn doc_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../docs/fault-matrix.md")
}

/// One cell: the field as a string; a number (or `<field>_ms`, as some writers give the
/// time) as text; "n/a" where a writer had nothing to say.
fn cell(v: &serde_json::Value, field: &str) -> String {
    let text = match (&v[field], &v[format!("{field}_ms")]) {
        (serde_json::Value::String(s), _) => s.clone(),
        (serde_json::Value::Number(n), _) => n.to_string(),
        (_, serde_json::Value::Number(ms)) => format!("{ms} ms"),
        _ => "n/a".to_owned(),
    };
    text.replace('|', "\\|").replace('\n', " ")
}

/// Rows produced by this build's test runs, by fault.
fn produced() -> BTreeMap<String, Vec<String>> {
    let mut rows = BTreeMap::new();
    let Ok(dir) = std::fs::read_dir(fault_matrix_dir()) else {
        return rows;
    };
    for e in dir.flatten() {
        let p = e.path();
        if p.extension().and_then(|x| x.to_str()) != Some("json") {
            continue;
        }
        let text = std::fs::read_to_string(&p).unwrap();
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            let v: serde_json::Value = serde_json::from_str(line)
                .unwrap_or_else(|e| panic!("{}: {e}: {line}", p.display()));
            if v["fault"].as_str().is_none_or(str::is_empty) {
                panic!("{}: a row without a fault name: {line}", p.display());
            }
            let cells: Vec<String> = FIELDS.iter().map(|f| cell(&v, f)).collect();
            rows.insert(cells[0].clone(), cells);
        }
    }
    rows
}

/// Rows of the committed table, by fault (first cell).
fn committed(text: &str) -> BTreeMap<String, Vec<String>> {
    text.lines()
        .filter(|l| l.starts_with("| ") && !l.starts_with("| fault ") && !l.starts_with("|---"))
        .map(|l| {
            let cells: Vec<String> = l
                .trim_matches('|')
                .split(" | ")
                .map(|c| c.trim().to_owned())
                .collect();
            (cells[0].clone(), cells)
        })
        .collect()
}

fn render(rows: &BTreeMap<String, Vec<String>>) -> String {
    let mut s = String::from(
        "# Fault matrix\n\n\
         Produced by the test suite, not typed: each test that injects a fault records its row\n\
         (`hil_tests::fault_matrix_row`, JSON lines under `target/fault-matrix/`), and\n\
         `HIL_WRITE_DOCS=1 cargo test -p hil-tests --test zz_fault_matrix` (after the tests)\n\
         writes this file. Without `HIL_WRITE_DOCS` that test checks that every fault the\n\
         suite produced is listed here. Times are those measured by the run that wrote the\n\
         file. Rows of tests that did not run are kept from the previous file.\n\n\
         | fault | how it is injected | outcome | time to safe output | records lost |\n\
         |---|---|---|---|---|\n",
    );
    for cells in rows.values() {
        s.push_str(&format!("| {} |\n", cells.join(" | ")));
    }
    s
}

#[test]
fn the_committed_fault_matrix_lists_every_fault_the_suite_produced() {
    let now = produced();
    let text = std::fs::read_to_string(doc_path()).unwrap_or_default();
    let mut have = committed(&text);
    if std::env::var("HIL_WRITE_DOCS").is_ok_and(|v| v == "1") {
        have.extend(now);
        std::fs::write(doc_path(), render(&have)).unwrap();
        println!("wrote {} ({} rows)", doc_path().display(), have.len());
        return;
    }
    if now.is_empty() {
        return skip(
            "the_committed_fault_matrix_lists_every_fault_the_suite_produced",
            &format!(
                "no rows under {}: run the fault tests first",
                fault_matrix_dir().display()
            ),
        );
    }
    let missing: Vec<&String> = now.keys().filter(|k| !have.contains_key(*k)).collect();
    assert!(
        missing.is_empty(),
        "docs/fault-matrix.md lacks {missing:?}: rerun the tests with HIL_WRITE_DOCS=1"
    );
    println!(
        "docs/fault-matrix.md lists all {} faults produced",
        now.len()
    );
}
