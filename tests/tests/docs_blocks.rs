//! Every code block in docs/ that is a command or a Python snippet runs here, as a reader
//! would type it, one document at a time in a scratch directory of its own (with
//! `examples/`, `python/` and `deploy/` of this checkout beside it), so a doc example
//! that stops working fails the suite instead of a lab engineer.
//!
//! Blocks are fenced and say what they are: `sh` and `python` run; `output` is what the
//! `sh` block before it prints, and each of its lines must be in that output (a trailing
//! `…` ends the comparison early), so a printed figure in the docs is the program's;
//! `toml` must parse (an experiment file must also pass `hil check`); `text` (layouts,
//! wire bytes, synopses) and `matlab` are read, not run. An indented or untagged block fails the test, so a new
//! example cannot slip past it.
//!
//! What the test machine is not, the rewrites below make up for, each printed with the
//! line it changed: `sudo` and `hil-rig` are pass-through (the suite runs as root; the
//! rig's private /dev/shm view needs the installed units), measurement durations shrink
//! to 1 s, the installed runs directory is the scratch `runs/`, `--rig lab1` is the
//! document's own rig, `deploy/install.sh` stages into the scratch directory, and the
//! serial card is `hil-daq-emulator` on a pseudo-terminal. Long-lived programs (daemon,
//! driver, console, `hil-jitter live`) must still be running after a few seconds and are
//! then stopped; a line ending in `&` runs until its block ends. Three kinds of line are
//! not run, and the test says so for each: `systemctl` and `journalctl` (no systemd as
//! PID 1 here; the units themselves are verified by jitter/tests/deploy.rs), `cargo test`
//! (the suite itself: the test target is checked to exist), and a comedi card's
//! `--selftest` (tests/tests/comedi_qemu.rs runs the selftest against comedi_test in a VM).
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use hil_tests::*;

/// How long a long-lived program must stay up to count as started.
const SERVE_FOR: Duration = Duration::from_secs(3);
/// Longest any one command may take (the 60 s realtime example is the longest; the
/// reproduction, a few minutes under load).
const COMMAND_LIMIT: Duration = Duration::from_secs(400);

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .into()
}

/// A fenced block: where it starts, its info string, its lines.
#[derive(Debug)]
struct Block {
    line: usize,
    lang: String,
    body: Vec<String>,
}

/// The fenced blocks of a Markdown text, and the places where a code block is not
/// fenced with a language.
fn blocks(text: &str) -> (Vec<Block>, Vec<String>) {
    let mut out = Vec::new();
    let mut bad = Vec::new();
    let lines: Vec<&str> = text.lines().collect();
    let mut i = 0;
    while i < lines.len() {
        let l = lines[i];
        let t = l.trim_start();
        if let Some(info) = t.strip_prefix("```") {
            let indent = l.len() - t.len();
            let start = i + 1;
            let mut body = Vec::new();
            i += 1;
            while i < lines.len() && !lines[i].trim_start().starts_with("```") {
                body.push(lines[i].get(indent..).unwrap_or("").to_owned());
                i += 1;
            }
            if info.trim().is_empty() {
                bad.push(format!("line {start}: a fence without a language"));
            }
            out.push(Block {
                line: start,
                lang: info.trim().to_owned(),
                body,
            });
        } else if l.starts_with("    ")
            && i > 0
            && lines[i - 1].trim().is_empty()
            && !l.trim_start().starts_with(['-', '*', '|'])
            && !lines[..i]
                .iter()
                .rev()
                .find(|p| !p.trim().is_empty())
                .is_some_and(|p| p.trim_start().starts_with(['-', '*']) || p.starts_with("  "))
        {
            bad.push(format!("line {}: an indented code block", i + 1));
        }
        i += 1;
    }
    (out, bad)
}

/// Shell lines of a block: continuations joined, comment-only lines dropped.
fn shell_lines(body: &[String]) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    for l in body {
        let t = l.trim();
        if cur.is_empty() && (t.is_empty() || t.starts_with('#')) {
            continue;
        }
        if let Some(head) = t.strip_suffix('\\') {
            cur.push_str(head.trim_end());
            cur.push(' ');
        } else {
            cur.push_str(t);
            out.push(std::mem::take(&mut cur));
        }
    }
    out
}

/// `NAME=value`: a shell variable the block's later lines use.
fn assignment(line: &str) -> bool {
    line.split_once('=').is_some_and(|(name, value)| {
        !name.is_empty()
            && name.chars().all(|c| c.is_ascii_uppercase() || c == '_')
            && !value.contains(' ')
    })
}

/// The words of a line before its comment.
fn words(line: &str) -> Vec<&str> {
    line.split(" #")
        .next()
        .unwrap()
        .split_whitespace()
        .filter(|w| *w != "sudo" && *w != "hil-rig")
        .collect()
}

/// What one document's blocks run against.
struct Scene {
    dir: PathBuf,
    shims: PathBuf,
    rig: String,
    /// Placeholders of the docs and what they stand for here.
    names: BTreeMap<&'static str, String>,
    /// Processes the scene keeps running (a rig, a card), stopped when it ends.
    _keep: Vec<Box<dyn std::any::Any>>,
}

fn shim_dir(root: &Path) -> PathBuf {
    let dir = root.join("bin");
    std::fs::create_dir_all(&dir).unwrap();
    let hil = hil_binary();
    let shims: [(&str, &str); 6] = [
        ("hil", ""),
        ("hil-daemon", "daemon"),
        ("hil-plant-sim", "plant-sim"),
        ("hil-daq", "daq"),
        ("hil-daq-emulator", "daq-emulator"),
        ("hil-jitter", "jitter"),
    ];
    for (name, sub) in shims {
        write_exe(
            &dir.join(name),
            &format!("#!/bin/sh\nexec {} {sub} \"$@\"\n", hil.display()),
        );
    }
    // Pass-through: the suite runs as root, and hil-rig's private view of /dev/shm needs
    // the installed units.
    write_exe(&dir.join("sudo"), "#!/bin/sh\nexec \"$@\"\n");
    write_exe(&dir.join("hil-rig"), "#!/bin/sh\nexec \"$@\"\n");
    dir
}

fn write_exe(path: &Path, text: &str) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::write(path, text).unwrap();
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(0o755)).unwrap();
}

impl Scene {
    fn new(root: &Path, doc: &str) -> Self {
        let stem = doc.trim_end_matches(".md");
        let dir = root.join(stem);
        std::fs::create_dir_all(dir.join("runs")).unwrap();
        for d in ["examples", "python", "deploy"] {
            std::os::unix::fs::symlink(repo().join(d), dir.join(d)).unwrap();
        }
        let mut s = Scene {
            shims: shim_dir(root),
            rig: rig(&format!("docs-{stem}")),
            dir,
            names: BTreeMap::new(),
            _keep: Vec::new(),
        };
        s.set_up(doc);
        s
    }

    /// What a document assumes exists before its first block: a running rig, recorded
    /// runs, a card.
    fn set_up(&mut self, doc: &str) {
        match doc {
            "console.md" | "lab-pc.md" => {
                self._keep
                    .push(Box::new(SimProcess::start(&self.rig, None)));
                // Real-time, as the installed service runs: the docs' 60 s realtime
                // example would lose its peer to a busy machine otherwise.
                self._keep.push(Box::new(ServingDaemon::start_rt(
                    &self.rig,
                    &self.dir.join("runs"),
                )));
            }
            "recording.md" => {
                let a = self.demo_run("pi", 3.0);
                let b = self.demo_run("pi-kp0", 0.0);
                self.names.insert("<run>", a);
                self.names.insert("<other run>", b);
            }
            "daq.md" => {
                let link = self.dir.join("card.tty");
                let child = Command::new(self.shims.join("hil-daq-emulator"))
                    .arg("--link")
                    .arg(&link)
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .unwrap();
                self._keep.push(Box::new(Running(child)));
                let until = Instant::now() + Duration::from_secs(10);
                while !link.exists() {
                    assert!(Instant::now() < until, "the emulator made no link");
                    std::thread::sleep(Duration::from_millis(20));
                }
                std::fs::write(
                    self.dir.join("daq.toml"),
                    daq_config(&self.rig, &link, 400, 10),
                )
                .unwrap();
            }
            _ => {}
        }
        if doc == "lab-pc.md" {
            // Runs named as the doc's comparison expects, on this rig, and a cyclictest
            // histogram as the doc's report reads.
            for name in ["before", "after"] {
                let exp = self.dir.join(format!("{name}.toml"));
                std::fs::write(
                    &exp,
                    hil_daemon::experiment_text::PiFfSine::new(name, "realtime", 2000.0, 1.0)
                        .kp(0.0)
                        // Its first cycles may miss samples while pages fault in.
                        .set("on_missed_sample = \"hold\"\npeer_lost_after = 2000")
                        .text(),
                )
                .unwrap();
                let o = self.command("hil").arg("run").arg(&exp).output().unwrap();
                assert!(
                    o.status.success(),
                    "hil run {name}: {}{}",
                    String::from_utf8_lossy(&o.stdout),
                    String::from_utf8_lossy(&o.stderr)
                );
            }
            let o = Command::new("cyclictest")
                .args(["-m", "-p80", "-a1", "-i100", "-l2000", "-h1000", "-q"])
                .output();
            match o {
                Ok(o) if o.status.success() => {
                    std::fs::write(self.dir.join("cyclictest-output.txt"), o.stdout).unwrap()
                }
                _ => skip("docs_blocks", "cyclictest did not run (package rt-tests)"),
            }
        }
    }

    /// A lockstep demo run of 1.2 s (the report example reads 0.5 to 1.0 s) into runs/.
    fn demo_run(&self, name: &str, kp: f64) -> String {
        let exp = self.dir.join(format!("{name}.toml"));
        std::fs::write(
            &exp,
            hil_daemon::experiment_text::PiFfSine::new(name, "lockstep", 10_000.0, 1.2)
                .kp(kp)
                .text(),
        )
        .unwrap();
        let before: Vec<_> = self.runs();
        let o = self
            .command("hil")
            .args(["demo", "--no-rt", "--output-dir", "runs", "--experiment"])
            .arg(&exp)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        self.runs()
            .into_iter()
            .find(|r| !before.contains(r))
            .expect("the demo wrote no run")
    }

    fn runs(&self) -> Vec<String> {
        std::fs::read_dir(self.dir.join("runs"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect()
    }

    fn command(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        let path = format!(
            "{}:{}",
            self.shims.display(),
            std::env::var("PATH").unwrap_or_default()
        );
        c.current_dir(&self.dir)
            .env("PATH", path)
            .env("HIL_RIG", &self.rig)
            .env("MPLBACKEND", "Agg")
            .env("PYTHONIOENCODING", "utf-8")
            .stdin(Stdio::null());
        c
    }

    /// The line as it runs here, and what was changed.
    fn rewrite(&self, line: &str) -> String {
        let mut l = line.to_owned();
        for (from, to) in &self.names {
            l = l.replace(from, to);
        }
        l = l.replace(
            "RUN_DIR",
            &format!("runs/{}", self.names.get("<run>").map_or("", |s| s)),
        );
        l = l.replace("/var/lib/piezo-hil/runs", "runs");
        l = l.replace("/etc/piezo-hil/experiments", "examples");
        l = l.replace("--rig lab1", &format!("--rig {}", self.rig));
        // Measurements of a minute or five: a second shows the command works.
        let w: Vec<&str> = l.split(' ').collect();
        let mut out: Vec<String> = Vec::new();
        let mut it = w.iter().peekable();
        while let Some(word) = it.next() {
            out.push((*word).to_owned());
            if *word == "--duration-s" && it.peek().is_some() {
                it.next();
                out.push("1".into());
            }
        }
        l = out.join(" ");
        let ws = words(&l);
        if ws.first() == Some(&"deploy/install.sh") && !ws.contains(&"--dry-run") {
            let code = l.split(" #").next().unwrap().trim_end().to_owned();
            l = format!(
                "{code} --destdir stage --no-user --no-build --bin-dir {}",
                self.shims.display()
            );
        }
        l
    }
}

/// A process stopped with SIGTERM (then SIGKILL) when dropped.
struct Running(Child);

impl Running {
    fn stop(&mut self) -> String {
        let pid = self.0.id() as i32;
        unsafe {
            libc::kill(pid, libc::SIGTERM);
        }
        let until = Instant::now() + Duration::from_secs(10);
        while self.0.try_wait().unwrap().is_none() {
            if Instant::now() > until {
                let _ = self.0.kill();
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.0.wait();
        let mut text = String::new();
        if let Some(mut e) = self.0.stderr.take() {
            let _ = e.read_to_string(&mut text);
        }
        text
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            self.stop();
        }
    }
}

/// Programs that serve until stopped.
fn long_lived(ws: &[&str]) -> bool {
    // `hil --rig NAME SUBCOMMAND`: the global option before the subcommand.
    let mut ws: Vec<&str> = ws.to_vec();
    if ws.len() > 2 && ws[1] == "--rig" {
        ws.drain(1..3);
    }
    match ws.as_slice() {
        ["hil" | "hil-jitter", "jitter", "live", ..] | ["hil-jitter", "live", ..] => true,
        ["hil", "daemon" | "daq-emulator" | "console" | "plant-sim", ..]
        | ["hil-daemon" | "hil-daq-emulator" | "hil-plant-sim", ..] => true,
        ["hil", "daq", rest @ ..] | ["hil-daq", rest @ ..] => !rest
            .iter()
            .any(|w| w.starts_with("--print") || *w == "--help"),
        _ => false,
    }
}

/// Why a line is not run here, if it is not.
fn not_run(ws: &[&str], text: &str) -> Option<String> {
    match ws {
        ["systemctl", ..] => Some(
            "no systemd as PID 1 here; the units are verified by jitter/tests/deploy.rs".into(),
        ),
        ["journalctl", ..] => Some("no journal here".into()),
        ["cargo", "test", ..] => {
            let t = ws.iter().position(|w| *w == "--test").map(|i| ws[i + 1]);
            let p = ws.iter().position(|w| *w == "-p").map(|i| ws[i + 1]);
            let dir = match p {
                Some("hil-tests") => "tests",
                Some(other) => panic!("cargo test -p {other}: not a package this test knows"),
                None => panic!("cargo test without -p in the docs"),
            };
            let file = repo()
                .join(dir)
                .join("tests")
                .join(format!("{}.rs", t.unwrap()));
            assert!(
                file.is_file(),
                "the docs run a test that does not exist: {text}"
            );
            Some(format!("a test of this suite ({} exists)", file.display()))
        }
        _ if ws.contains(&"--selftest") => Some(
            "needs a comedi card; tests/tests/comedi_qemu.rs runs the selftest against \
             comedi_test in a VM"
                .into(),
        ),
        _ => None,
    }
}

/// Runs one shell line to its end, with a limit.
fn run_to_end(scene: &Scene, line: &str) -> Result<String, String> {
    // The same limit for every line; what it printed goes to the block's `output`.
    let mut child = scene
        .command("bash")
        .args(["-c", line])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = wait_limited(&mut child, COMMAND_LIMIT);
    match out {
        Some((true, text)) => Ok(text),
        Some((false, text)) => Err(text),
        None => Err(format!("still running after {COMMAND_LIMIT:?}")),
    }
}

fn wait_limited(child: &mut Child, limit: Duration) -> Option<(bool, String)> {
    let mut so = child.stdout.take().unwrap();
    let mut se = child.stderr.take().unwrap();
    let a = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = so.read_to_string(&mut s);
        s
    });
    let b = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = se.read_to_string(&mut s);
        s
    });
    let until = Instant::now() + limit;
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break Some(s);
        }
        if Instant::now() > until {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let text = format!("{}{}", a.join().unwrap(), b.join().unwrap());
    status.map(|s| (s.success(), text))
}

/// Starts a long-lived line; it must still run after [`SERVE_FOR`].
fn start(scene: &Scene, vars: &str, line: &str) -> Result<Running, String> {
    let mut child = scene
        .command("bash")
        .args(["-c", &format!("{vars}exec {line}")])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let until = Instant::now() + SERVE_FOR;
    while Instant::now() < until {
        if let Some(s) = child.try_wait().unwrap() {
            let mut text = String::new();
            child
                .stderr
                .take()
                .unwrap()
                .read_to_string(&mut text)
                .unwrap();
            return Err(format!("exited ({s}) instead of serving: {text}"));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(Running(child))
}

/// Runs a document's blocks in order; returns what failed.
fn run_doc(root: &Path, doc: &str, report: &mut Vec<String>) -> Vec<String> {
    let text = std::fs::read_to_string(repo().join("docs").join(doc)).unwrap();
    let (blocks, bad) = blocks(&text);
    let mut failed: Vec<String> = bad.iter().map(|b| format!("{doc} {b}")).collect();
    if !blocks.iter().any(|b| b.lang == "sh" || b.lang == "python") {
        check_data_blocks(doc, &blocks, &mut failed, report);
        return failed;
    }
    let scene = Scene::new(root, doc);
    // What the last `sh` block printed, for an `output` block after it.
    let mut printed = String::new();
    for b in &blocks {
        let at = format!("{doc}:{}", b.line);
        match b.lang.as_str() {
            "sh" => {
                let mut background = Vec::new();
                let mut vars = String::new();
                printed.clear();
                for line in shell_lines(&b.body) {
                    let ws = words(&line);
                    if assignment(&line) {
                        let run = scene.rewrite(&line);
                        report.push(format!("{at} sets `{line}` as `{run}`"));
                        vars.push_str(&run);
                        vars.push_str("; ");
                        continue;
                    }
                    if let Some(why) = not_run(&ws, &line) {
                        report.push(format!("{at} not run: `{line}`: {why}"));
                        continue;
                    }
                    let run = scene.rewrite(&line);
                    if run != line {
                        report.push(format!("{at} runs `{line}` as `{run}`"));
                    } else {
                        report.push(format!("{at} runs `{line}`"));
                    }
                    let code = run.split(" #").next().unwrap().trim().to_owned();
                    let result = if let Some(bg) = code.strip_suffix('&') {
                        start(&scene, &vars, bg.trim()).map(|r| background.push(r))
                    } else if long_lived(&words(&code)) {
                        start(&scene, &vars, &code).map(|mut r| {
                            r.stop();
                        })
                    } else {
                        run_to_end(&scene, &format!("{vars}{code}"))
                            .map(|out| printed.push_str(&out))
                    };
                    if let Err(e) = result {
                        failed.push(format!("{at}: `{run}`: {e}"));
                    }
                }
                for mut r in background {
                    r.stop();
                }
            }
            "output" => {
                let missing: Vec<&str> = b
                    .body
                    .iter()
                    .map(|l| l.trim().trim_end_matches('…').trim_end_matches([',', ' ']))
                    .filter(|l| !l.is_empty() && !printed.contains(l))
                    .collect();
                if missing.is_empty() {
                    report.push(format!("{at} is what the block before it printed"));
                } else {
                    failed.push(format!(
                        "{at}: the docs show lines the commands before did not print:\n  {}\nthey printed:\n{printed}",
                        missing.join("\n  ")
                    ));
                }
            }
            "python" => {
                let mut script = b.body.join("\n");
                for (from, to) in &scene.names {
                    script = script.replace(from, to);
                }
                report.push(format!("{at} runs the Python snippet"));
                let mut child = scene
                    .command("python3")
                    .args(["-c", &script])
                    .stdout(Stdio::piped())
                    .stderr(Stdio::piped())
                    .spawn()
                    .unwrap();
                match wait_limited(&mut child, COMMAND_LIMIT) {
                    Some((true, _)) => {}
                    Some((false, e)) => failed.push(format!("{at}: python: {e}")),
                    None => failed.push(format!("{at}: python still running")),
                }
            }
            _ => {}
        }
    }
    check_data_blocks(doc, &blocks, &mut failed, report);
    failed
}

/// TOML blocks parse, experiment files pass `hil check`; every block's language is one
/// this test knows.
fn check_data_blocks(
    doc: &str,
    blocks: &[Block],
    failed: &mut Vec<String>,
    report: &mut Vec<String>,
) {
    for b in blocks {
        let at = format!("{doc}:{}", b.line);
        match b.lang.as_str() {
            "toml" => {
                let text = b.body.join("\n");
                if let Err(e) = text.parse::<toml::Table>() {
                    failed.push(format!("{at}: not TOML: {e}"));
                    continue;
                }
                if text.contains("mode =") && text.contains("rate_hz") {
                    let f = std::env::temp_dir().join(format!(
                        "hil-docs-{}-{}.toml",
                        std::process::id(),
                        b.line
                    ));
                    std::fs::write(&f, &text).unwrap();
                    let o = Command::new(hil_binary())
                        .arg("check")
                        .arg(&f)
                        .output()
                        .unwrap();
                    if !o.status.success() {
                        failed.push(format!(
                            "{at}: hil check refuses it: {}",
                            String::from_utf8_lossy(&o.stderr)
                        ));
                    }
                    report.push(format!("{at} passes hil check"));
                    let _ = std::fs::remove_file(f);
                } else {
                    report.push(format!("{at} parses as TOML"));
                }
            }
            "sh" | "python" | "output" | "text" | "matlab" => {}
            "" => {}
            other => failed.push(format!(
                "{at}: a block in {other:?}, which this test does not know"
            )),
        }
    }
}

#[test]
fn every_command_and_python_snippet_in_the_docs_runs() {
    if unsafe { libc::geteuid() } != 0 {
        skip(
            "docs_blocks",
            "not root: the docs' sudo lines (measurements at SCHED_FIFO) need it",
        );
        return;
    }
    for module in ["numpy", "pandas", "matplotlib"] {
        let ok = Command::new("python3")
            .args(["-c", &format!("import {module}")])
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            skip(
                "docs_blocks",
                &format!("python3 cannot import {module} (.ci/run installs it)"),
            );
            return;
        }
    }
    let root = std::env::temp_dir().join(format!("hil-docs-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root).unwrap();
    let mut docs: Vec<String> = std::fs::read_dir(repo().join("docs"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".md"))
        .collect();
    docs.sort();
    let mut report = Vec::new();
    let mut failed = Vec::new();
    for doc in &docs {
        failed.extend(run_doc(&root, doc, &mut report));
    }
    println!("{}", report.join("\n"));
    let ran = report.iter().filter(|r| r.contains(" runs ")).count();
    let shown = report
        .iter()
        .filter(|r| r.contains(" is what the block"))
        .count();
    println!("{shown} output blocks match what their commands printed");
    println!("{ran} commands and snippets ran");
    assert!(
        ran >= 30,
        "only {ran} commands ran: did the docs lose their examples?"
    );
    assert!(failed.is_empty(), "{}", failed.join("\n"));
    assert!(shown >= 3, "only {shown} output blocks were compared");

    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn the_block_reader_finds_what_the_docs_hold() {
    let (b, bad) = blocks(
        "text\n\n```sh\nhil a \\\n  --b\n# c\nhil d   # e\n```\n\n    hil indented\n\n- a list\n\n  ```toml\n  x = 1\n  ```\n",
    );
    assert_eq!(b.len(), 2);
    assert_eq!(b[0].lang, "sh");
    assert_eq!(shell_lines(&b[0].body), ["hil a --b", "hil d   # e"]);
    assert!(assignment("R=/var/lib/piezo-hil/runs"));
    assert!(!assignment("hil run a=b"));
    assert_eq!(b[1].body, ["x = 1"]);
    assert_eq!(bad, ["line 10: an indented code block"]);
    assert!(long_lived(&words("sudo hil-rig hil-jitter live  # x")));
    assert!(!long_lived(&words("hil daq --print-config")));
    assert!(long_lived(&words("hil --rig lab1 console --read-only")));
    assert!(not_run(&words("sudo systemctl start x"), "").is_some());
}
