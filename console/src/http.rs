//! The console's HTTP and WebSocket side: the page, its JSON API, the runs' files and
//! `/metrics`, behind one guard that checks every request's peer.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use axum::body::{Body, Bytes};
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{ConnectInfo, DefaultBodyLimit, Path, Request, State};
use axum::http::{header, HeaderMap, HeaderValue, Method, StatusCode};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde_json::{json, Value};
use shm_schema::*;

use crate::message::{self, ClientMessage, MAX_MESSAGE_BYTES};
use crate::rig::{Shared, CONTROL_SET};

/// How the console was started.
#[derive(Clone, Debug)]
pub struct Settings {
    /// The rig.
    pub rig: String,
    /// The token other machines must present; `None`: loopback only.
    pub token: Option<String>,
    /// No start, stop, safe or set.
    pub read_only: bool,
    /// The daemon's output directory (its run directories).
    pub runs_dir: PathBuf,
    /// Where the experiment files to pick from are.
    pub experiments_dir: PathBuf,
}

/// What every handler gets.
#[derive(Clone)]
pub struct App {
    /// The rig threads' state.
    pub shared: Arc<Shared>,
    /// How the console was started.
    pub settings: Arc<Settings>,
}

const INDEX: &str = include_str!("../assets/index.html");
const CONSOLE_JS: &str = include_str!("../assets/console.js");
const CONSOLE_CSS: &str = include_str!("../assets/console.css");
const UPLOT_JS: &str = include_str!("../assets/uPlot.iife.min.js");
const UPLOT_CSS: &str = include_str!("../assets/uPlot.min.css");
const UPLOT_LICENSE: &str = include_str!("../assets/uPlot.LICENSE");

/// The console's routes.
pub fn router(app: App) -> Router {
    Router::new()
        .route("/", get(index))
        .route("/assets/{file}", get(asset))
        .route("/api/state", get(state))
        .route("/api/timing", get(timing))
        .route("/api/experiments", get(experiments))
        .route("/api/experiments/{name}", get(experiment))
        .route("/api/command", post(command))
        .route("/api/runs", get(runs))
        .route("/runs/{*path}", get(run_file))
        .route("/metrics", get(metrics))
        .route("/ws", get(ws))
        .fallback(|| async { refuse(StatusCode::NOT_FOUND, "no such page") })
        .layer(DefaultBodyLimit::max(MAX_MESSAGE_BYTES))
        .layer(middleware::from_fn_with_state(app.clone(), guard))
        .with_state(app)
}

fn refuse(code: StatusCode, msg: &str) -> Response {
    (code, Json(json!({"ok": false, "error": msg}))).into_response()
}

/// Comparison that takes as long whatever the first differing byte is.
fn same(a: &str, b: &str) -> bool {
    a.len() == b.len()
        && a.bytes()
            .zip(b.bytes())
            .fold(0u8, |acc, (x, y)| acc | (x ^ y))
            == 0
}

fn presented_token(headers: &HeaderMap, query: Option<&str>) -> Option<String> {
    if let Some(v) = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
    {
        if let Some(t) = v.strip_prefix("Bearer ") {
            return Some(t.trim().to_owned());
        }
    }
    for c in headers.get_all(header::COOKIE) {
        for part in c.to_str().unwrap_or("").split(';') {
            if let Some(t) = part.trim().strip_prefix("hil_token=") {
                return Some(t.to_owned());
            }
        }
    }
    query?
        .split('&')
        .find_map(|kv| kv.strip_prefix("token="))
        .map(str::to_owned)
}

/// Whether `host` (a Host header) names this machine's loopback: a page of another site
/// that rebinds its name to 127.0.0.1 still sends its own name, and is refused.
fn loopback_host(host: &str) -> bool {
    let name = match host.strip_prefix('[') {
        Some(rest) => rest.split(']').next().unwrap_or(""),
        None => host.rsplit_once(':').map_or(host, |(h, _)| h),
    };
    name == "localhost"
        || name
            .parse::<std::net::IpAddr>()
            .is_ok_and(|ip| ip.is_loopback())
}

/// Every request passes here. A peer on this machine needs nothing more (whoever can
/// reach loopback can run `hil stop` too); any other peer needs the token, checked per
/// request whatever address the console is bound to.
async fn guard(
    State(app): State<App>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    req: Request,
    next: Next,
) -> Response {
    let ip = match peer.ip() {
        std::net::IpAddr::V6(v6) => v6
            .to_ipv4_mapped()
            .map_or(std::net::IpAddr::V6(v6), Into::into),
        v4 => v4,
    };
    let mut set_cookie = None;
    if ip.is_loopback() {
        let host = req
            .headers()
            .get(header::HOST)
            .and_then(|h| h.to_str().ok())
            .unwrap_or("");
        if app.settings.token.is_none() && !loopback_host(host) {
            return refuse(
                StatusCode::FORBIDDEN,
                "refused: this console answers only pages it served itself (Host must be localhost or 127.0.0.1)",
            );
        }
    } else {
        let Some(token) = &app.settings.token else {
            return refuse(
                StatusCode::FORBIDDEN,
                &format!(
                    "refused: {ip} is not this machine; the console answers other machines \
                     only when started with --bind and --token"
                ),
            );
        };
        match presented_token(req.headers(), req.uri().query()) {
            Some(t) if same(&t, token) => {
                set_cookie = Some(format!("hil_token={t}; HttpOnly; SameSite=Strict; Path=/"));
            }
            Some(_) => return refuse(StatusCode::UNAUTHORIZED, "refused: wrong token"),
            None => {
                return refuse(
                    StatusCode::UNAUTHORIZED,
                    "refused: a token is needed from other machines (open the URL the \
                     console printed, with ?token=, or send Authorization: Bearer TOKEN)",
                )
            }
        }
    }
    // A JSON body cannot be sent cross-site without a preflight this console never
    // answers, so a page elsewhere cannot post a command through the lab's browser.
    if req.method() == Method::POST {
        let json = req
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .is_some_and(|v| v.starts_with("application/json"));
        if !json {
            return refuse(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "refused: commands are JSON (Content-Type: application/json)",
            );
        }
    }
    let mut resp = next.run(req).await;
    if let Some(c) = set_cookie.and_then(|c| HeaderValue::from_str(&c).ok()) {
        resp.headers_mut().insert(header::SET_COOKIE, c);
    }
    resp
}

async fn index() -> Response {
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            // Nothing from the network: the page loads only what this console serves.
            (header::CONTENT_SECURITY_POLICY, "default-src 'self'; img-src 'self' data:; style-src 'self' 'unsafe-inline'; connect-src 'self'"),
        ],
        INDEX,
    )
        .into_response()
}

async fn asset(Path(file): Path<String>) -> Response {
    let (body, kind) = match file.as_str() {
        "console.js" => (CONSOLE_JS, "text/javascript; charset=utf-8"),
        "console.css" => (CONSOLE_CSS, "text/css; charset=utf-8"),
        "uPlot.iife.min.js" => (UPLOT_JS, "text/javascript; charset=utf-8"),
        "uPlot.min.css" => (UPLOT_CSS, "text/css; charset=utf-8"),
        "uPlot.LICENSE" => (UPLOT_LICENSE, "text/plain; charset=utf-8"),
        _ => return refuse(StatusCode::NOT_FOUND, "no such asset"),
    };
    ([(header::CONTENT_TYPE, kind)], body).into_response()
}

fn state_name(s: u32) -> &'static str {
    match s {
        STATE_IDLE => "idle",
        STATE_RUNNING => "running",
        STATE_FINISHED => "finished",
        STATE_FAULTED => "faulted",
        _ => "unknown",
    }
}

/// The state panel's data.
pub fn state_json(app: &App) -> Value {
    let st = app.shared.status.lock().unwrap();
    let d = &st.detail;
    let sub = st.submitted.clone().unwrap_or(Value::Null);
    let running = st.state == STATE_RUNNING;
    let pick = |key: &str| -> Value {
        match &d[key] {
            Value::Null if running || st.run_id == sub["run_id"].as_u64().unwrap_or(u64::MAX) => {
                sub[key].clone()
            }
            v => v.clone(),
        }
    };
    let name = match (&d["running"], &d["experiment"]) {
        (Value::String(n), _) | (_, Value::String(n)) => Value::String(n.clone()),
        _ => Value::Null,
    };
    let rate = pick("rate_hz");
    let (last_k, last_t) = app.shared.timing.lock().unwrap().last.unwrap_or((0, 0.0));
    let elapsed = if running {
        last_t
    } else {
        rate.as_f64()
            .filter(|r| *r > 0.0)
            .map_or(0.0, |r| st.cycles_done as f64 / r)
    };
    let ended = matches!(st.state, STATE_FINISHED | STATE_FAULTED);
    let end = if ended && !d["end"].is_null() {
        Value::String(crate::runs::describe_end(&d["end"]))
    } else {
        Value::Null
    };
    let peer = &d["io_peer"];
    let io_peer = if running {
        json!({"up": st.daemon_up, "text": "in the run (missed samples count its lapses)"})
    } else if peer.is_null() && d.get("io_peer").is_some() {
        json!({"up": false, "text": "has never answered (is hil-plant-sim or hil-daq running?)"})
    } else if let Some(ms) = peer["last_answer_ms_ago"].as_f64() {
        json!({"up": ms < 1000.0, "age_ms": ms, "text": format!("last answer {ms:.0} ms ago")})
    } else {
        json!({"up": Value::Null, "text": "not known"})
    };
    let sub_err = app.shared.subscribe_error.lock().unwrap().clone();
    json!({
        "type": "state",
        "rig": app.settings.rig,
        "read_only": app.settings.read_only,
        "daemon_up": st.daemon_up,
        "error": st.error,
        "answer_age_s": st.last_answer.map(|t| t.elapsed().as_secs_f64()),
        "state": state_name(st.state),
        "run_id": st.run_id,
        "experiment": name,
        "mode": pick("mode"),
        "rate_hz": rate,
        "io_source": pick("io_source"),
        "output_dir": pick("output_dir"),
        "cycles_done": st.cycles_done,
        "cycles_total": st.cycles_total,
        "progress": if st.cycles_total > 0 { st.cycles_done as f64 / st.cycles_total as f64 } else { 0.0 },
        "elapsed_s": elapsed,
        "last_k": last_k,
        "missed": st.missed,
        "overruns": st.overruns,
        "end": end,
        "fault": d["fault"],
        "write_error": d["write_error"],
        "io_peer": io_peer,
        "parameters": d["parameters"],
        "changes": d["changes"],
        "telemetry": {
            "subscribed": app.shared.subscribed.load(std::sync::atomic::Ordering::Relaxed),
            "error": sub_err,
            "records": app.shared.records.load(std::sync::atomic::Ordering::Relaxed),
            "lost": app.shared.lost.load(std::sync::atomic::Ordering::Relaxed),
        },
    })
}

async fn state(State(app): State<App>) -> Json<Value> {
    Json(state_json(&app))
}

async fn timing(State(app): State<App>) -> Json<Value> {
    Json(app.shared.timing.lock().unwrap().to_json())
}

async fn experiments(State(app): State<App>) -> Json<Value> {
    let dir = &app.settings.experiments_dir;
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.ends_with(".toml") && experiment_name_ok(n))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    Json(json!({"dir": dir.display().to_string(), "files": names}))
}

fn experiment_name_ok(n: &str) -> bool {
    !n.starts_with('.')
        && n.len() <= 200
        && n.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

async fn experiment(State(app): State<App>, Path(name): Path<String>) -> Response {
    if !experiment_name_ok(&name) || !name.ends_with(".toml") {
        return refuse(
            StatusCode::BAD_REQUEST,
            "refused: not an experiment file name",
        );
    }
    let path = app.settings.experiments_dir.join(&name);
    match hil_daemon::experiment::read_experiment_file(&path) {
        Ok(text) => Json(json!({"ok": true, "name": name, "text": text})).into_response(),
        Err(e) => refuse(StatusCode::NOT_FOUND, &format!("{e}")),
    }
}

async fn command(
    State(app): State<App>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    body: Bytes,
) -> Response {
    match message::parse(&body) {
        Ok(msg) => {
            let (code, v) = execute(&app, peer, msg).await;
            (code, Json(v)).into_response()
        }
        Err(e) => refuse(StatusCode::BAD_REQUEST, &e.0),
    }
}

/// Carries out one client message; the status code and the JSON answer.
pub async fn execute(app: &App, peer: SocketAddr, msg: ClientMessage) -> (StatusCode, Value) {
    if msg.changes_the_rig() && app.settings.read_only {
        return (
            StatusCode::FORBIDDEN,
            json!({"ok": false, "error": "refused: this console is read-only (started with --read-only)"}),
        );
    }
    let bad = |e: String| (StatusCode::OK, json!({"ok": false, "error": e}));
    match msg {
        ClientMessage::State => (StatusCode::OK, state_json(app)),
        ClientMessage::Check { text, origin } => match check(&text, &origin) {
            Ok((msg, _)) => (StatusCode::OK, json!({"ok": true, "message": msg})),
            Err(e) => bad(e),
        },
        ClientMessage::Start { text, origin } => {
            let exp = match check(&text, &origin) {
                Ok((_, exp)) => exp,
                Err(e) => return bad(e),
            };
            match app.shared.call(CONTROL_SUBMIT, 0, text).await {
                Ok(a) if a.code == ANSWER_OK => {
                    app.shared.status.lock().unwrap().submitted = Some(json!({
                        "run_id": a.run_id,
                        "name": exp.file.name,
                        "mode": format!("{:?}", exp.file.mode).to_lowercase(),
                        "rate_hz": exp.file.rate_hz,
                    }));
                    (
                        StatusCode::OK,
                        json!({"ok": true, "message": a.text, "run_id": a.run_id}),
                    )
                }
                Ok(a) => bad(format!("the daemon refused: {}", a.text)),
                Err(e) => bad(e),
            }
        }
        ClientMessage::Stop | ClientMessage::Safe => {
            let safe = matches!(msg, ClientMessage::Safe);
            match app.shared.call(CONTROL_STOP, 0, String::new()).await {
                Ok(a) if a.code == ANSWER_OK => (
                    StatusCode::OK,
                    json!({"ok": true, "message": if safe {
                        "outputs safe: the run was stopped; between runs the daemon holds the outputs at idle.safe_output".to_owned()
                    } else {
                        format!("{} (outputs go safe, the summary is kept)", a.text)
                    }}),
                ),
                Ok(a) if safe => (
                    StatusCode::OK,
                    json!({"ok": true, "message": format!("{}: the outputs are already at the daemon's idle safe value", a.text)}),
                ),
                Ok(a) => bad(format!("the daemon refused: {}", a.text)),
                Err(e) => bad(e),
            }
        }
        ClientMessage::Set {
            name,
            value,
            at_cycle,
        } => {
            let run_id = {
                let st = app.shared.status.lock().unwrap();
                if st.state == STATE_RUNNING {
                    st.run_id
                } else {
                    0
                }
            };
            let mut req =
                json!({"name": name, "value": value, "who": format!("console {}", peer.ip())});
            if let Some(k) = at_cycle {
                req["at_cycle"] = json!(k);
            }
            match app.shared.call(CONTROL_SET, run_id, req.to_string()).await {
                Ok(a) if a.code == ANSWER_OK => {
                    let v: Value = serde_json::from_str(&a.text).unwrap_or(json!({"text": a.text}));
                    (
                        StatusCode::OK,
                        json!({"ok": true, "message": format!("{name} = {value} applied at cycle {}", v["k"]), "change": v}),
                    )
                }
                Ok(a) => bad(a.text),
                Err(e) => bad(e),
            }
        }
    }
}

/// `hil check`'s rules and words, without a daemon.
fn check(text: &str, origin: &str) -> Result<(String, hil_daemon::experiment::Experiment), String> {
    match hil_daemon::experiment::Experiment::parse(text, origin) {
        Ok(exp) => Ok((
            format!(
                "{}: ok — {} cycles at {} Hz ({:?}), evaluation from cycle {}",
                exp.file.name, exp.cycles, exp.file.rate_hz, exp.file.mode, exp.eval_start
            ),
            exp,
        )),
        Err(e) => Err(format!("{:#}", anyhow::Error::from(e))),
    }
}

async fn runs(State(app): State<App>) -> Json<Value> {
    let dir = app.settings.runs_dir.clone();
    Json(
        tokio::task::spawn_blocking(move || crate::runs::list(&dir))
            .await
            .unwrap_or(Value::Null),
    )
}

async fn run_file(State(app): State<App>, Path(rel): Path<String>, req: Request) -> Response {
    let path = match crate::runs::resolve(&app.settings.runs_dir, &rel) {
        Ok(p) => p,
        Err(e) => {
            return refuse(
                if e.starts_with("no such") {
                    StatusCode::NOT_FOUND
                } else {
                    StatusCode::FORBIDDEN
                },
                &e,
            )
        }
    };
    let download = req
        .uri()
        .query()
        .is_some_and(|q| q.split('&').any(|kv| kv == "download=1"));
    match tokio::fs::read(&path).await {
        Ok(bytes) => {
            let mut resp = Response::new(Body::from(bytes));
            let h = resp.headers_mut();
            h.insert(
                header::CONTENT_TYPE,
                HeaderValue::from_static(crate::runs::content_type(&path)),
            );
            // A run's own report page may not run scripts against the console.
            h.insert(
                header::CONTENT_SECURITY_POLICY,
                HeaderValue::from_static(
                    "default-src 'self'; style-src 'self' 'unsafe-inline'; script-src 'none'",
                ),
            );
            if download {
                let name = path
                    .file_name()
                    .unwrap_or_default()
                    .to_string_lossy()
                    .into_owned();
                if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{name}\"")) {
                    h.insert(header::CONTENT_DISPOSITION, v);
                }
            }
            resp
        }
        Err(e) => refuse(StatusCode::NOT_FOUND, &format!("cannot read {rel}: {e}")),
    }
}

async fn metrics(State(app): State<App>) -> Response {
    (
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        crate::metrics::render(&app.shared, &app.settings.rig),
    )
        .into_response()
}

async fn ws(
    State(app): State<App>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    upgrade: WebSocketUpgrade,
) -> Response {
    upgrade
        .max_message_size(MAX_MESSAGE_BYTES)
        .max_frame_size(MAX_MESSAGE_BYTES)
        .on_upgrade(move |socket| session(socket, app, peer))
}

/// One page's live feed: scope chunks as they come, state and timing twice a second, and
/// answers to the commands it sends.
async fn session(mut socket: WebSocket, app: App, peer: SocketAddr) {
    let mut scope = app.shared.scope.subscribe();
    let mut tick = tokio::time::interval(Duration::from_millis(500));
    loop {
        let out: Option<String> = tokio::select! {
            chunk = scope.recv() => match chunk {
                Ok(c) => Some(c.to_string()),
                Err(tokio::sync::broadcast::error::RecvError::Lagged(n)) => {
                    Some(json!({"type": "lagged", "chunks": n}).to_string())
                }
                Err(tokio::sync::broadcast::error::RecvError::Closed) => return,
            },
            _ = tick.tick() => {
                let st = state_json(&app).to_string();
                if socket.send(Message::Text(st.into())).await.is_err() {
                    return;
                }
                Some(app.shared.timing.lock().unwrap().to_json().to_string())
            }
            msg = socket.recv() => match msg {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return,
                Some(Ok(Message::Text(t))) => Some(match message::parse(t.as_str().as_bytes()) {
                    Ok(m) => {
                        let (_, mut v) = execute(&app, peer, m).await;
                        let answer = v.get("type").is_none();
                        if answer {
                            v["type"] = json!("answer");
                        }
                        v.to_string()
                    }
                    Err(e) => json!({"type": "error", "error": e.0}).to_string(),
                }),
                Some(Ok(Message::Binary(_))) => Some(
                    json!({"type": "error", "error": "message refused: binary messages are not understood; send JSON text"}).to_string(),
                ),
                Some(Ok(_)) => None,
            },
        };
        if let Some(text) = out {
            if socket.send(Message::Text(text.into())).await.is_err() {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loopback_hosts() {
        for h in ["localhost:8470", "127.0.0.1:1", "[::1]:80", "127.0.0.1"] {
            assert!(loopback_host(h), "{h}");
        }
        for h in ["evil.example:8470", "10.0.0.1:8470", "", "[fe80::1]:1"] {
            assert!(!loopback_host(h), "{h}");
        }
    }

    #[test]
    fn tokens() {
        assert!(same("abc", "abc"));
        assert!(!same("abc", "abd"));
        assert!(!same("abc", "abcd"));
        let mut h = HeaderMap::new();
        h.insert(
            header::COOKIE,
            HeaderValue::from_static("a=1; hil_token=xyz"),
        );
        assert_eq!(presented_token(&h, None).as_deref(), Some("xyz"));
        assert_eq!(
            presented_token(&HeaderMap::new(), Some("a=1&token=q")).as_deref(),
            Some("q")
        );
    }
}
