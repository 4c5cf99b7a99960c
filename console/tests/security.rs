//! The console's guard against the outside: a request from another machine is refused
//! without the token and served with it (on a real non-loopback address, in a network
//! namespace this test makes), a run's files are served and nothing beside them, and
//! malformed HTTP and WebSocket input gets a clear refusal while the console goes on.
//! No daemon runs here: the console's own answers are under test.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::Command;

use futures_util::{SinkExt, StreamExt};
use hil_console::{app, serve, Settings};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;

const TOKEN: &str = "s3cret-token-for-the-test";

fn settings(tag: &str, token: Option<&str>, runs: &Path, read_only: bool) -> Settings {
    Settings {
        rig: format!("t-console-{tag}-{}", std::process::id()),
        token: token.map(str::to_owned),
        read_only,
        runs_dir: runs.to_owned(),
        experiments_dir: runs.to_owned(),
    }
}

/// Starts a console on `bind` (port 0) in the current runtime; its address.
async fn start(bind: &str, s: Settings) -> SocketAddr {
    let listener = tokio::net::TcpListener::bind((bind, 0)).await.unwrap();
    let addr = listener.local_addr().unwrap();
    let a = app(s, None).unwrap();
    tokio::spawn(serve(listener, a, std::future::pending()));
    addr
}

/// One HTTP/1.1 exchange written by hand, so nothing normalises the path on the way:
/// the status code and the body.
async fn raw(addr: SocketAddr, request: &str) -> (u16, String) {
    let mut s = TcpStream::connect(addr).await.unwrap();
    // The console may answer (413) and close before it has read all of a large body.
    let _ = s.write_all(request.as_bytes()).await;
    let mut out = Vec::new();
    let mut piece = [0u8; 4096];
    while let Ok(n) = s.read(&mut piece).await {
        if n == 0 {
            break;
        }
        out.extend_from_slice(&piece[..n]);
    }
    let text = String::from_utf8_lossy(&out).into_owned();
    let code = text
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no status line in {text:?}"));
    let body = text.split_once("\r\n\r\n").map_or("", |x| x.1).to_owned();
    (code, body)
}

async fn get(addr: SocketAddr, path: &str, extra: &str) -> (u16, String) {
    raw(
        addr,
        &format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n{extra}\r\n"),
    )
    .await
}

async fn post(addr: SocketAddr, body: &str, ctype: &str) -> (u16, String) {
    raw(
        addr,
        &format!(
            "POST /api/command HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\
             Content-Type: {ctype}\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        ),
    )
    .await
}

fn runs_tree(tag: &str) -> PathBuf {
    let root = std::env::temp_dir().join(format!("console-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(root.join("runs/exp-1")).unwrap();
    std::fs::write(
        root.join("runs/exp-1/summary.json"),
        r#"{"experiment":"exp","end":{"reason":"completed"}}"#,
    )
    .unwrap();
    std::fs::write(root.join("secret.txt"), "SECRET-OUTSIDE-RUNS").unwrap();
    root
}

/// A network namespace with one non-loopback address, removed on drop.
struct Netns(String);

impl Netns {
    fn make(name: &str) -> Result<Self, String> {
        let ip = |args: &[&str]| -> Result<(), String> {
            let out = Command::new("ip")
                .args(args)
                .output()
                .map_err(|e| format!("ip: {e}"))?;
            if out.status.success() {
                Ok(())
            } else {
                Err(format!(
                    "ip {}: {}",
                    args.join(" "),
                    String::from_utf8_lossy(&out.stderr).trim()
                ))
            }
        };
        ip(&["netns", "add", name])?;
        let ns = Netns(name.to_owned());
        ip(&["-n", name, "link", "set", "lo", "up"])?;
        // A veth pair, not a dummy interface: not every kernel has the dummy driver.
        ip(&[
            "-n", name, "link", "add", "hil0", "type", "veth", "peer", "name", "hil1",
        ])?;
        ip(&["-n", name, "addr", "add", "10.77.0.1/24", "dev", "hil0"])?;
        ip(&["-n", name, "addr", "add", "10.77.0.2/24", "dev", "hil1"])?;
        ip(&["-n", name, "link", "set", "hil0", "up"])?;
        ip(&["-n", name, "link", "set", "hil1", "up"])?;
        Ok(ns)
    }

    /// Moves the calling thread (only) into the namespace.
    fn enter(&self) {
        let f = std::fs::File::open(format!("/run/netns/{}", self.0)).unwrap();
        // SAFETY: setns on a valid namespace file; it affects only this thread.
        let rc = unsafe { libc::setns(std::os::fd::AsRawFd::as_raw_fd(&f), libc::CLONE_NEWNET) };
        assert_eq!(rc, 0, "setns: {}", std::io::Error::last_os_error());
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        let _ = Command::new("ip").args(["netns", "del", &self.0]).output();
    }
}

#[test]
fn another_machine_needs_the_token() {
    let name = format!("hilc{}", std::process::id());
    let ns = match Netns::make(&name) {
        Ok(ns) => ns,
        Err(e) => {
            return hil_test_support::skip(format!(
                "cannot make a network namespace with a non-loopback address (needs root \
                 and iproute2): {e}"
            ))
        }
    };
    let root = runs_tree("netns");
    let runs = root.join("runs");
    // Sockets belong to the namespace of the thread that makes them: this thread, and the
    // single-threaded runtime on it, live in the namespace.
    std::thread::scope(|sc| {
        sc.spawn(|| {
            ns.enter();
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(async {
                let with = start("10.77.0.1", settings("tok", Some(TOKEN), &runs, false)).await;
                let without = start("10.77.0.1", settings("notok", None, &runs, false)).await;
                // The peer of a connection to 10.77.0.1 made here is 10.77.0.1: not loopback.
                let (c, b) = get(with, "/api/state", "").await;
                assert_eq!(c, 401, "{b}");
                assert!(b.contains("a token is needed"), "{b}");
                let (c, b) = get(
                    with,
                    "/api/state",
                    "Authorization: Bearer wrong-token-0123456\r\n",
                )
                .await;
                assert_eq!(c, 401, "{b}");
                assert!(b.contains("wrong token"), "{b}");
                let (c, b) = get(
                    with,
                    "/api/state",
                    &format!("Authorization: Bearer {TOKEN}\r\n"),
                )
                .await;
                assert_eq!(c, 200, "{b}");
                assert!(b.contains("\"rig\""), "{b}");
                let (c, _) = get(with, &format!("/?token={TOKEN}"), "").await;
                assert_eq!(c, 200);
                let (c, b) = get(with, "/metrics", &format!("Cookie: hil_token={TOKEN}\r\n")).await;
                assert_eq!(c, 200, "{b}");
                // A console without a token refuses every other machine, whatever its bind.
                let (c, b) = get(
                    without,
                    "/api/state",
                    &format!("Authorization: Bearer {TOKEN}\r\n"),
                )
                .await;
                assert_eq!(c, 403, "{b}");
                assert!(b.contains("not this machine"), "{b}");
                let (c, b) = get(without, "/", "").await;
                assert_eq!(c, 403, "{b}");
            });
        });
    });
    let _ = std::fs::remove_dir_all(&root);
}

#[tokio::test]
async fn only_files_of_runs_are_served() {
    let root = runs_tree("paths");
    let addr = start(
        "127.0.0.1",
        settings("paths", None, &root.join("runs"), false),
    )
    .await;
    let (c, b) = get(addr, "/runs/exp-1/summary.json", "").await;
    assert_eq!(c, 200, "{b}");
    assert!(b.contains("completed"));
    for path in [
        "/runs/../secret.txt",
        "/runs/exp-1/../../secret.txt",
        "/runs/..%2fsecret.txt",
        "/runs/exp-1/..%2f..%2fsecret.txt",
        "/runs/%2e%2e/secret.txt",
        "/runs/exp-1/%2e%2e/%2e%2e/secret.txt",
        "/runs//etc/passwd",
        "/runs/exp-1/.%2e/.%2e/secret.txt",
        "/runs/exp-1",
    ] {
        let (c, b) = get(addr, path, "").await;
        assert!(matches!(c, 400 | 403 | 404), "{path}: {c} {b}");
        assert!(!b.contains("SECRET-OUTSIDE-RUNS"), "{path} leaked: {b}");
    }
    // The runs list names the run and says how it ended.
    let (c, b) = get(addr, "/api/runs", "").await;
    assert_eq!(c, 200);
    assert!(b.contains("exp-1") && b.contains("completed"), "{b}");
    let _ = std::fs::remove_dir_all(&root);
}

#[tokio::test]
async fn malformed_input_is_refused_and_the_console_goes_on() {
    let root = runs_tree("malformed");
    let runs = root.join("runs");
    let addr = start("127.0.0.1", settings("malformed", None, &runs, false)).await;
    // Commands over HTTP.
    let (c, b) = post(addr, "{not json", "application/json").await;
    assert_eq!(c, 400, "{b}");
    assert!(b.contains("not JSON"), "{b}");
    let (c, b) = post(
        addr,
        r#"{"cmd":"set","name":"kp","value":"NaN"}"#,
        "application/json",
    )
    .await;
    assert_eq!(c, 400, "{b}");
    let (c, b) = post(addr, r#"{"cmd":"stop"}"#, "text/plain").await;
    assert_eq!(c, 415, "{b}");
    let big = format!(r#"{{"cmd":"check","text":"{}"}}"#, "x".repeat(200_000));
    let (c, _) = post(addr, &big, "application/json").await;
    assert_eq!(c, 413);
    // `hil check`'s words for a bad experiment.
    let (c, b) = post(
        addr,
        r#"{"cmd":"check","text":"name = 3","origin":"bad.toml"}"#,
        "application/json",
    )
    .await;
    assert_eq!(c, 200);
    assert!(b.contains("\"ok\":false") && b.contains("bad.toml"), "{b}");
    // Not HTTP at all.
    let (c, _) = raw(addr, "\x16\x03\x01garbage\r\n\r\n").await;
    assert_eq!(c, 400);
    // A page of another site, rebinding its name to 127.0.0.1, sends its own Host.
    let (c, b) = raw(
        addr,
        "GET /api/state HTTP/1.1\r\nHost: evil.example\r\nConnection: close\r\n\r\n",
    )
    .await;
    assert_eq!(c, 403, "{b}");

    // WebSocket messages.
    let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
        .await
        .unwrap();
    let cases: Vec<Message> = vec![
        Message::text("{"),
        Message::text("[]"),
        Message::text(r#"{"cmd":"launch"}"#),
        Message::text(r#"{"cmd":"set","name":"../kp","value":1}"#),
        Message::text(r#"{"cmd":"set","name":"kp","value":1e400}"#),
        Message::binary(vec![0u8, 159, 146, 150]),
    ];
    let n = cases.len();
    for m in cases {
        ws.send(m).await.unwrap();
    }
    let mut errors = 0;
    while errors < n {
        let msg = ws.next().await.expect("console closed the socket").unwrap();
        if let Message::Text(t) = msg {
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            if v["type"] == "error" {
                assert!(v["error"].as_str().unwrap().contains("refused"), "{v}");
                errors += 1;
            }
        }
    }
    // Still answering on the same socket.
    ws.send(Message::text(r#"{"cmd":"state"}"#)).await.unwrap();
    loop {
        if let Message::Text(t) = ws.next().await.unwrap().unwrap() {
            let v: serde_json::Value = serde_json::from_str(&t).unwrap();
            if v["type"] == "state" && v["rig"].is_string() {
                break;
            }
        }
    }
    // An oversized message ends that socket, not the console.
    let _ = ws.send(Message::text("x".repeat(200_000))).await;
    let mut closed = false;
    while let Some(m) = ws.next().await {
        if m.is_err() || matches!(m, Ok(Message::Close(_))) {
            closed = true;
            break;
        }
    }
    assert!(closed);
    let (c, _) = get(addr, "/api/state", "").await;
    assert_eq!(c, 200);
    let _ = std::fs::remove_dir_all(&root);
}

#[tokio::test]
async fn read_only_refuses_commands_and_metrics_parse() {
    let root = runs_tree("ro");
    let addr = start("127.0.0.1", settings("ro", None, &root.join("runs"), true)).await;
    for cmd in [
        r#"{"cmd":"stop"}"#,
        r#"{"cmd":"safe"}"#,
        r#"{"cmd":"set","name":"kp","value":1}"#,
        r#"{"cmd":"start","text":""}"#,
    ] {
        let (c, b) = post(addr, cmd, "application/json").await;
        assert_eq!(c, 403, "{cmd}: {b}");
        assert!(b.contains("read-only"), "{b}");
    }
    let (c, b) = get(addr, "/metrics", "").await;
    assert_eq!(c, 200);
    let samples = hil_console::metrics::parse(&b).unwrap_or_else(|e| panic!("{e}\n{b}"));
    for name in [
        "hil_daemon_up",
        "hil_rig_state",
        "hil_io_peer_up",
        "hil_cycles_done",
        "hil_cycles_total",
        "hil_missed_samples",
        "hil_overruns",
        "hil_limited_cycles",
        "hil_console_telemetry_lost_total",
        "hil_wake_latency_seconds",
        "hil_sample_to_actuation_seconds_count",
    ] {
        assert!(
            samples.iter().any(|(n, _, _)| n == name),
            "{name} missing:\n{b}"
        );
    }
    assert!(samples
        .iter()
        .any(|(n, l, _)| n == "hil_wake_latency_seconds" && l.contains("quantile=\"0.999\"")));
    // Every line is a comment or `name{labels} value`.
    for line in b.lines().filter(|l| !l.starts_with('#')) {
        assert!(
            line.contains("{rig=\"") && line.rsplit_once(' ').is_some(),
            "{line}"
        );
    }
    let _ = std::fs::remove_dir_all(&root);
}
