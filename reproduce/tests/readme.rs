//! The README's result tables are what `hil reproduce --readme` writes today, byte for
//! byte, and every tolerance they state holds.
//!
//! This is the command's own function ([`regenerate`]) at the command's settings (the full
//! sections, not `--quick`), so a change of any number, band or wording fails here until
//! the README is regenerated.
use std::path::Path;

use hil_reproduce::readme::{claims, misses, regenerate, SECTIONS};
use hil_reproduce::run::run_sections;

fn readme_path() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../README.md")
}

#[test]
fn readme_tables_regenerate_byte_identical_and_every_claim_holds() {
    let path = readme_path();
    let text = std::fs::read_to_string(&path).unwrap();
    let new = match regenerate(&text, &path) {
        Ok(new) => new,
        Err(e) => panic!("{e}"),
    };
    if new != text {
        let first = text
            .lines()
            .zip(new.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(text.lines().count().min(new.lines().count()));
        panic!(
            "README.md differs from `hil reproduce --readme` at line {}:\n  README: {:?}\n  now:    {:?}\n\
             run `cargo run --release --bin hil -- reproduce --readme` and review the diff",
            first + 1,
            text.lines().nth(first).unwrap_or(""),
            new.lines().nth(first).unwrap_or("")
        );
    }
}

/// Each line's band, checked row by row so a failure names the row; and each line covers
/// the rows the README names (the frequencies of the tables, every Chen quantity shown).
#[test]
fn every_row_is_inside_the_band_the_readme_states() {
    let rows = run_sections(&SECTIONS, false, |_, _| Ok(())).unwrap();
    let count = |label: &str, n: usize| {
        let c: Vec<_> = claims().into_iter().filter(|c| c.label == label).collect();
        let covered: usize = c.iter().map(|c| c.rows(&rows).len()).sum();
        assert_eq!(covered, n, "{label}");
    };
    // Table 3.1 at every printed frequency: 1, 10, 20, 50, 80, 100, 150, 200, 400 Hz.
    count("Edardar Table 3.1 max \\|e\\|", 9);
    // Table 5.1: ten frequencies per column, H∞ split in three bands that cover all ten.
    count("Edardar Table 5.1 PI", 10);
    count("Table 5.1 H∞", 10);
    count("Table 5.1 SMC", 10);
    count("Hwang et al. Table I, 36 µm: PID", 7);
    let missed = misses(&rows).unwrap();
    assert!(missed.is_empty(), "{}", missed.join("\n"));
}

/// Results that are this implementation's, not the paper's: pinned with their reasons so a
/// change that happens to meet the paper is noticed (and the README's wording revisited).
#[test]
fn results_where_the_papers_claim_does_not_hold_are_pinned() {
    let rows = run_sections(&["chen"], false, |_, _| Ok(())).unwrap();
    let get = |exp: &str, q: &str| {
        rows.iter()
            .find(|r| r.experiment == exp && r.quantity.starts_with(q))
            .unwrap_or_else(|| panic!("{exp} {q}"))
            .ours
    };
    // Chen's 34 Hz: "within 1 %" in the paper; the loop's own bandwidth at 1/ε = 3000
    // (its Fig. 7: 1 % up to about 33.6 Hz) puts 34 Hz just outside, at 1.014 %.
    let e34 = get("Chen 34 Hz sine", "steady");
    assert!((e34 - 1.014).abs() < 0.001, "{e34}");
    // Chen's 30 Hz: the paper's claims hold, at 0.79 %, 89.5 V and 2.75 ms.
    assert!((get("Chen 30 Hz cosine", "steady") - 0.79).abs() < 0.005);
    assert!(get("Chen 30 Hz cosine", "peak") < 90.0);
    assert!(get("Chen 30 Hz cosine", "settling") < 3e-3);
}
