//! `hil console` in a real browser (Debian's headless Chromium through chromedriver)
//! against a rig running a realtime experiment on the simulator: the scope's y trace
//! moves, the trigger holds a periodic reference still, a drag zooms and pauses, an
//! uploaded file is checked with the daemon's messages, the page starts and stops the run,
//! a parameter refused by the daemon shows its refusal, and a screenshot of the page lands in the run directory. Once the daemon
//! publishes its tunable parameters, a change of kp from the page is found in the
//! recording at one cycle with the RETUNED flag, u continuous across it.
use std::io::{BufRead, BufReader};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fantoccini::actions::{InputSource, MouseActions, PointerAction, MOUSE_BUTTON_LEFT};
use fantoccini::{Client, ClientBuilder, Locator};
use hil_tests::*;
use serde_json::{json, Value};

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
use shm_schema::TELEMETRY_RETUNED as RETUNED;

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Everything the page needs: simulator, daemon in real time, console, chromedriver.
struct Lab {
    dir: PathBuf,
    url: String,
    driver_port: u16,
    _procs: Vec<Killed>,
    _sim: SimProcess,
}

impl Lab {
    fn start(tag: &str) -> Self {
        let rig = rig(tag);
        let dir = std::env::temp_dir().join(&rig);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("experiments")).unwrap();
        // 2 kHz: real time on a loaded 2-core VM without turning RT throttling off. The
        // sampled loop is stable up to kp ≈ 3 · 2/46.5 ≈ 0.13 at this rate.
        let exp = PiFfSine::new(tag, "realtime", 2000.0, 60.0)
            .kp(0.05)
            .set("on_missed_sample = \"hold\"\npeer_lost_after = 2000")
            .text();
        std::fs::write(dir.join("experiments").join(format!("{tag}.toml")), exp).unwrap();
        let sim = SimProcess::start(&rig, None);
        let daemon = Command::new(hil_binary())
            .args(["daemon", "--brief", "--rig", &rig, "--output-dir"])
            .arg(dir.join("runs"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .expect("spawn hil daemon");
        let mut procs = vec![Killed(daemon)];
        let until = Instant::now() + Duration::from_secs(20);
        loop {
            let ok = Command::new(hil_binary())
                .args(["--rig", &rig, "status"])
                .stdin(Stdio::null())
                .output()
                .unwrap()
                .status
                .success();
            if ok {
                break;
            }
            assert!(
                Instant::now() < until,
                "hil daemon did not answer within 20 s"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
        let mut console = Command::new(hil_binary())
            .args(["--rig", &rig, "console", "--port", "0", "--runs"])
            .arg(dir.join("runs"))
            .arg("--experiments")
            .arg(dir.join("experiments"))
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .spawn()
            .expect("spawn hil console");
        let mut line = String::new();
        BufReader::new(console.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        procs.push(Killed(console));
        let url = line
            .split_whitespace()
            .find(|w| w.starts_with("http://"))
            .unwrap_or_else(|| panic!("no URL in the console's first line: {line:?}"))
            .to_owned();
        let driver_port = free_port();
        let driver = Command::new(CHROMEDRIVER)
            .arg(format!("--port={driver_port}"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn chromedriver");
        procs.push(Killed(driver));
        Self {
            dir,
            url,
            driver_port,
            _procs: procs,
            _sim: sim,
        }
    }

    fn profile(&self) -> PathBuf {
        self.dir.join("chromium-profile")
    }

    async fn browser(&self) -> Client {
        let profile = self.profile();
        std::fs::create_dir_all(&profile).unwrap();
        let mut caps = serde_json::Map::new();
        caps.insert(
            "goog:chromeOptions".into(),
            json!({
                "binary": CHROMIUM,
                "args": ["--headless", "--no-sandbox", "--disable-gpu",
                         "--disable-background-networking", "--disable-component-update",
                         format!("--user-data-dir={}", profile.display()),
                         "--window-size=1400,1900"],
            }),
        );
        let until = Instant::now() + Duration::from_secs(20);
        loop {
            let c = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
                .capabilities(caps.clone())
                .connect(&format!("http://127.0.0.1:{}", self.driver_port))
                .await;
            match c {
                Ok(c) => return c,
                Err(e) if Instant::now() > until => panic!("chromedriver: {e}"),
                Err(_) => tokio::time::sleep(Duration::from_millis(200)).await,
            }
        }
    }
}

// A test that panics never closes its session, and killing chromedriver leaves the
// browser it started running (four such, at 80 % of a core together, slowed a later CI
// run): every process of this lab's browser profile goes with the lab.
impl Drop for Lab {
    fn drop(&mut self) {
        let mark = format!("--user-data-dir={}", self.profile().display());
        let Ok(procs) = std::fs::read_dir("/proc") else {
            return;
        };
        for p in procs.flatten() {
            let Some(pid) = p.file_name().to_str().and_then(|n| n.parse::<i32>().ok()) else {
                continue;
            };
            let cmdline = std::fs::read(p.path().join("cmdline")).unwrap_or_default();
            if cmdline.split(|&b| b == 0).any(|arg| arg == mark.as_bytes()) {
                // SAFETY: kill on a pid read from /proc; at worst it is gone already.
                unsafe { libc::kill(pid, libc::SIGKILL) };
            }
        }
    }
}

/// Clicks the element with `id`, as a user would.
async fn click(c: &Client, id: &str) {
    c.find(Locator::Id(id))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
}

async fn js(c: &Client, expr: &str) -> Value {
    c.execute(&format!("return {expr};"), vec![]).await.unwrap()
}

/// Waits (up to `limit`, which only bounds a hang) until `expr` is truthy in the page.
async fn until(c: &Client, expr: &str, limit: Duration) -> Value {
    let end = Instant::now() + limit;
    loop {
        let v = js(c, expr).await;
        if !(v.is_null() || v == json!(false) || v == json!("") || v == json!(0)) {
            return v;
        }
        if Instant::now() > end {
            let state = js(c, "JSON.stringify(window.hilConsole.state)").await;
            panic!("the page never showed {expr}; state {state}");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

fn unusable() -> Option<String> {
    if !may_use_fifo() {
        return Some("SCHED_FIFO is not allowed here (run as root, as CI does)".into());
    }
    for p in [CHROMIUM, CHROMEDRIVER] {
        if !Path::new(p).exists() {
            return Some(format!(
                "{p} is missing: apt-get install chromium chromium-driver"
            ));
        }
    }
    None
}

/// The run directory the daemon made for the running run.
fn run_dir(lab: &Lab, state: &Value) -> PathBuf {
    if let Some(d) = state["output_dir"].as_str() {
        return PathBuf::from(d);
    }
    std::fs::read_dir(lab.dir.join("runs"))
        .unwrap()
        .filter_map(|e| e.ok())
        .max_by_key(|e| e.metadata().and_then(|m| m.modified()).ok())
        .expect("a run directory")
        .path()
}

/// Both tests drive a real-time daemon on this machine's two cores: one at a time.
fn serial() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

async fn start_from_page(c: &Client, tag: &str) {
    until(
        c,
        "window.hilConsole.state && window.hilConsole.state.daemon_up",
        Duration::from_secs(30),
    )
    .await;
    until(
        c,
        &format!(
            "[...document.querySelectorAll('#exp-list option')].some(o => o.value == '{tag}.toml')"
        ),
        Duration::from_secs(20),
    )
    .await;
    c.find(Locator::Id("exp-list"))
        .await
        .unwrap()
        .select_by_value(&format!("{tag}.toml"))
        .await
        .unwrap();
    let msg = until(
        c,
        "document.getElementById('control-msg').textContent",
        Duration::from_secs(20),
    )
    .await;
    assert!(
        msg.as_str().unwrap().contains(": ok —"),
        "check of the picked file: {msg}"
    );
    click(c, "start").await;
    until(c, "window.hilConsole.state.state == 'running' && window.hilConsole.state.telemetry.records > 0", Duration::from_secs(30)).await;
}

/// The scope's own controls, as a user works them: the trigger, a drag to zoom, and an
/// experiment file picked from disk.
async fn trigger_zoom_and_upload(c: &Client, lab: &Lab) {
    // Triggered, each redraw starts on an upward crossing of the 10 Hz reference's
    // mid-level, so successive views start a whole number of periods apart.
    const PERIOD: f64 = 0.1;
    click(c, "trigger").await;
    let mut starts = Vec::new();
    for _ in 0..5 {
        let d = js(c, "window.hilConsole.draws").await.as_u64().unwrap();
        until(
            c,
            &format!("window.hilConsole.draws > {d}"),
            Duration::from_secs(10),
        )
        .await;
        let v = js(c, "window.hilConsole.view").await;
        let t0 = v["t0"].as_f64().unwrap();
        let tend = v["tEnd"].as_f64().unwrap();
        assert!(t0 + 0.5 <= tend + 1e-9, "the view ends past the data: {v}");
        let before = js(c, &format!("window.hilConsole.rAt({})", t0 - 0.004)).await;
        let after = js(c, &format!("window.hilConsole.rAt({})", t0 + 0.004)).await;
        assert!(
            before.as_f64().unwrap() < after.as_f64().unwrap(),
            "the triggered view at t = {t0} does not start on a rising r: {before} then {after}"
        );
        starts.push(t0);
        tokio::time::sleep(Duration::from_millis(150)).await;
    }
    for w in starts.windows(2) {
        let periods = (w[1] - w[0]) / PERIOD;
        assert!(
            (periods - periods.round()).abs() < 0.05,
            "triggered views {starts:?} are not whole periods apart"
        );
    }
    assert!(
        starts.last() > starts.first(),
        "the triggered view never moved on: {starts:?}"
    );
    click(c, "trigger").await;

    // A drag across the top plot zooms into it and pauses the scope; Reset zoom resumes.
    let over = c.find(Locator::Css("#plot-ry .u-over")).await.unwrap();
    let (_, _, width, _) = over.rectangle().await.unwrap();
    let drag = MouseActions::new("mouse".into())
        .then(PointerAction::MoveToElement {
            element: over.clone(),
            duration: None,
            x: -width / 4.0,
            y: 0.0,
        })
        .then(PointerAction::Down {
            button: MOUSE_BUTTON_LEFT,
        })
        .then(PointerAction::MoveBy {
            duration: Some(Duration::from_millis(200)),
            x: width / 4.0,
            y: 0.0,
        })
        .then(PointerAction::Up {
            button: MOUSE_BUTTON_LEFT,
        });
    c.perform_actions(drag).await.unwrap();
    until(
        c,
        "window.hilConsole.isZoomed() && window.hilConsole.isPaused()",
        Duration::from_secs(5),
    )
    .await;
    let x = js(c, "window.hilConsole.xRange()").await;
    let span = x[1].as_f64().unwrap() - x[0].as_f64().unwrap();
    assert!(
        span > 0.05 && span < 0.4,
        "a drag over a quarter of a 0.5 s window shows {span} s"
    );
    let d = js(c, "window.hilConsole.draws").await.as_u64().unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(
        js(c, "window.hilConsole.draws").await.as_u64().unwrap(),
        d,
        "the scope kept drawing while zoomed"
    );
    click(c, "unzoom").await;
    until(
        c,
        &format!("!window.hilConsole.isZoomed() && window.hilConsole.draws > {d}"),
        Duration::from_secs(5),
    )
    .await;

    // Files picked from disk are checked by the daemon, with its messages and line.
    let good = lab.dir.join("picked.toml");
    std::fs::write(
        &good,
        PiFfSine::new("picked", "realtime", 2000.0, 1.0).text(),
    )
    .unwrap();
    let bad = lab.dir.join("picked-bad.toml");
    let bad_text = PiFfSine::new("picked-bad", "realtime", 2000.0, 1.0)
        .text()
        .replace("frequency = 10.0", "frequency = -10.0");
    let bad_line = 1 + bad_text
        .lines()
        .position(|l| l == "frequency = -10.0")
        .unwrap();
    std::fs::write(&bad, &bad_text).unwrap();
    let (text, class) = pick(c, &good, "picked: ok").await;
    assert_eq!(class, "ok", "{text}");
    let (text, class) = pick(c, &bad, "picked-bad.toml").await;
    assert_eq!(class, "bad", "{text}");
    assert!(
        text.contains(&format!("picked-bad.toml:{bad_line}: reference.frequency"))
            && text.contains("got -10"),
        "the refusal names the file, the line {bad_line}, the key and the value: {text}"
    );
    println!("picked file with a bad value: {text}");
    // A file that is not TOML: the parser's line and column.
    let broken = lab.dir.join("picked-broken.toml");
    let mut lines: Vec<String> = PiFfSine::new("picked-broken", "realtime", 2000.0, 1.0)
        .text()
        .lines()
        .map(str::to_owned)
        .collect();
    lines.insert(3, "rate_hz = = 2000".into());
    std::fs::write(&broken, lines.join("\n")).unwrap();
    let (text, class) = pick(c, &broken, "picked-broken.toml").await;
    assert_eq!(class, "bad", "{text}");
    assert!(
        text.contains("line 4"),
        "the refusal of a file that is not TOML names its line: {text}"
    );
    println!("picked broken file: {text}");
}

/// Picks `path` in the page's file chooser, as a user would; the control message once it
/// shows `shows`, and its class (`ok` or `bad`).
async fn pick(c: &Client, path: &Path, shows: &str) -> (String, Value) {
    let file = c.find(Locator::Id("exp-file")).await.unwrap();
    if js(c, "document.getElementById('exp-file').value").await != json!("") {
        file.clear().await.unwrap();
    }
    file.send_keys(&path.display().to_string()).await.unwrap();
    let msg = until(
        c,
        &format!(
            "(m => m.textContent.includes({shows:?}) && m.textContent)(document.getElementById('control-msg'))"
        ),
        Duration::from_secs(20),
    )
    .await;
    let class = js(c, "document.getElementById('control-msg').className").await;
    (msg.as_str().unwrap().to_owned(), class)
}

#[test]
fn the_page_watches_starts_and_stops_a_realtime_run() {
    if let Some(why) = unusable() {
        return hil_test_support::skip(why);
    }
    let _one = serial();
    let lab = Lab::start("console-browser");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let c = lab.browser().await;
        c.goto(&lab.url).await.unwrap();
        start_from_page(&c, "console-browser").await;

        // The y trace updates: the points received and the redraws both grow.
        let y0 = until(&c, "window.hilConsole.yPoints", Duration::from_secs(20))
            .await
            .as_u64()
            .unwrap();
        let d0 = js(&c, "window.hilConsole.draws").await.as_u64().unwrap();
        until(
            &c,
            &format!("window.hilConsole.yPoints > {y0} && window.hilConsole.draws > {d0}"),
            Duration::from_secs(20),
        )
        .await;
        let n = js(
            &c,
            "uPlot && document.querySelectorAll('#plot-ry canvas').length",
        )
        .await;
        assert!(n.as_u64().unwrap() >= 1, "no uPlot canvas");

        // A refusal from the daemon is shown as it said it.
        c.find(Locator::Id("tune-name"))
            .await
            .unwrap()
            .send_keys("kp")
            .await
            .unwrap();
        c.find(Locator::Id("tune-value"))
            .await
            .unwrap()
            .send_keys("-1")
            .await
            .unwrap();
        click(&c, "tune-set").await;
        let refusal = until(
            &c,
            "document.getElementById('tune-msg').textContent",
            Duration::from_secs(20),
        )
        .await;
        let class = js(&c, "document.getElementById('tune-msg').className").await;
        assert_eq!(class, "bad", "{refusal}");
        println!("refusal shown: {refusal}");
        let params = js(&c, "window.hilConsole.state.parameters").await;
        if params.is_array() {
            assert!(refusal.as_str().unwrap().contains("refused"), "{refusal}");
        }

        trigger_zoom_and_upload(&c, &lab).await;

        // Timing histograms filled, and the page's picture in the run directory.
        until(
            &c,
            "window.hilConsole.timing && window.hilConsole.timing.wake.count > 1000",
            Duration::from_secs(30),
        )
        .await;
        tokio::time::sleep(Duration::from_secs(1)).await;
        let state = js(&c, "window.hilConsole.state").await;
        let dir = run_dir(&lab, &state);
        let png = c.screenshot().await.unwrap();
        let shot = dir.join("console.png");
        std::fs::write(&shot, &png).unwrap();
        println!("screenshot: {}", shot.display());

        click(&c, "stop").await;
        let end = until(
            &c,
            "document.getElementById('st-end').textContent",
            Duration::from_secs(30),
        )
        .await;
        assert!(
            end.as_str().unwrap().contains("stopped on request"),
            "{end}"
        );
        let summary: Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(summary["end"]["reason"], "stopped", "{summary}");
        // The past runs panel lists it with the screenshot among its files.
        until(
            &c,
            "document.querySelector('#runs tbody').textContent.includes('console.png')",
            Duration::from_secs(30),
        )
        .await;
        c.close().await.unwrap();
    });
    assert!(std::fs::metadata(lab.dir.join("runs")).is_ok());
}

/// Online tuning from the page: kp changed at one cycle, recorded with its flag, and u
/// continuous across the change.
#[test]
fn a_parameter_changed_from_the_page_is_in_the_recording() {
    if let Some(why) = unusable() {
        return hil_test_support::skip(why);
    }
    let _one = serial();
    let lab = Lab::start("console-tune");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let dir = rt.block_on(async {
        let c = lab.browser().await;
        c.goto(&lab.url).await.unwrap();
        start_from_page(&c, "console-tune").await;
        until(
            &c,
            "window.hilConsole.state.last_k > 4000",
            Duration::from_secs(30),
        )
        .await;
        let params = js(&c, "window.hilConsole.state.parameters").await;
        if !params.is_array() {
            c.close().await.unwrap();
            return None;
        }
        until(
            &c,
            "document.querySelector('#params input[data-name=\"kp\"]')",
            Duration::from_secs(10),
        )
        .await;
        let input = c
            .find(Locator::Css("#params input[data-name=\"kp\"]"))
            .await
            .unwrap();
        input.clear().await.unwrap();
        input.send_keys("0.08").await.unwrap();
        c.find(Locator::Css("#params .p button"))
            .await
            .unwrap()
            .click()
            .await
            .unwrap();
        let msg = until(
            &c,
            "document.getElementById('tune-msg').textContent",
            Duration::from_secs(20),
        )
        .await;
        assert_eq!(
            js(&c, "document.getElementById('tune-msg').className").await,
            "ok",
            "{msg}"
        );
        until(
            &c,
            "(window.hilConsole.state.changes || []).length > 0",
            Duration::from_secs(20),
        )
        .await;
        let state = js(&c, "window.hilConsole.state").await;
        click(&c, "stop").await;
        until(&c, "window.hilConsole.state.end", Duration::from_secs(30)).await;
        c.close().await.unwrap();
        Some((run_dir(&lab, &state), state["changes"][0].clone()))
    });
    let Some((dir, change)) = dir else {
        return hil_test_support::skip(
            "the daemon publishes no tunable parameters (online tuning, CONTROL_SET, is not \
             in this build yet)",
        );
    };
    let recs = hil_recorder::read_npy(&dir.join(hil_recorder::NPY_FILE)).unwrap();
    let flagged: Vec<_> = recs.iter().filter(|r| r.flags & RETUNED != 0).collect();
    assert_eq!(flagged.len(), 1, "one cycle carries the change");
    let k = flagged[0].seq;
    assert_eq!(change["k"].as_u64(), Some(k), "{change}");
    let i = recs.iter().position(|r| r.seq == k).unwrap();
    let du = |j: usize| (recs[j].u - recs[j - 1].u).abs();
    let before = (1..i).map(du).fold(0.0, f64::max);
    assert!(
        du(i) <= before,
        "u jumps at the change: |Δu| {} at k = {k}, at most {before} before",
        du(i)
    );
}
