//! `hil console`: the lab console, a web page for one running rig. It is an ordinary
//! client process like `hil status` and `hil-jitter live`: a client of the daemon's
//! control service and a subscriber of its telemetry, never on the loop's path.
//!
//! The HTTP side is axum on tokio: it is well kept, it sits on tower (so limits and
//! guards are middleware, not code in each handler), and WebSocket support is built in,
//! which the live scope needs. The iceoryx2 ports are neither async nor `Send`, so two
//! ordinary threads own them ([`rig`]) and hand their data to tokio through broadcast
//! channels and shared state. Both threads and tokio's workers leave the daemon's
//! real-time core first.
//!
//! Security: loopback by default; another address needs `--bind` and a token, and the
//! token is checked per request on the peer's address, not inferred from the bind. See
//! docs/console.md.
#![deny(missing_docs)]

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};

pub mod http;
pub mod message;
pub mod metrics;
pub mod rig;
pub mod runs;

pub use http::Settings;

/// Default port: unassigned in IANA's list and free of the usual lab services.
pub const DEFAULT_PORT: u16 = 8470;

/// `hil console`'s options.
#[derive(clap::Args, Debug, Clone)]
pub struct ConsoleArgs {
    /// Port to listen on; 0 picks a free one (the URL is printed).
    #[arg(long, default_value_t = DEFAULT_PORT)]
    pub port: u16,
    /// Address to listen on. Anything but loopback also needs --token or --token-file.
    #[arg(long, default_value = "127.0.0.1")]
    pub bind: IpAddr,
    /// Token that requests from other machines must carry.
    #[arg(long, env = "HIL_CONSOLE_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
    /// File whose first line is the token (keeps it out of the process list).
    #[arg(long, conflicts_with = "token")]
    pub token_file: Option<PathBuf>,
    /// Watch only: no start, stop, outputs-safe or parameter changes.
    #[arg(long)]
    pub read_only: bool,
    /// The daemon's output directory, where its run directories are.
    #[arg(long, default_value = "runs")]
    pub runs: PathBuf,
    /// Directory of experiment files the page offers (default: experiments/ if it
    /// exists, else examples/).
    #[arg(long)]
    pub experiments: Option<PathBuf>,
    /// The daemon's real-time core, which the console stays off (default: the built-in
    /// daemon configuration's).
    #[arg(long)]
    pub rt_cpu: Option<usize>,
}

/// The token from the options, checked: non-empty, no whitespace or control characters,
/// at least 16 characters.
fn token(args: &ConsoleArgs) -> Result<Option<String>> {
    let t = match (&args.token, &args.token_file) {
        (Some(t), _) => t.clone(),
        (None, Some(p)) => std::fs::read_to_string(p)
            .with_context(|| format!("reading the token file {}", p.display()))?
            .lines()
            .next()
            .unwrap_or("")
            .trim()
            .to_owned(),
        (None, None) => return Ok(None),
    };
    if t.len() < 16
        || !t
            .chars()
            .all(|c| c.is_ascii_graphic() && c != ';' && c != '&')
    {
        bail!("the token must be at least 16 printable characters, without spaces, ';' or '&'");
    }
    Ok(Some(t))
}

/// Starts the rig threads and returns the console's app for `settings`.
pub fn app(settings: Settings, rt_cpu: Option<usize>) -> Result<http::App> {
    let shared = rig::start(&settings.rig, rt_cpu)?;
    Ok(http::App {
        shared,
        settings: Arc::new(settings),
    })
}

/// Serves `app` on `listener` until `stop` resolves.
pub async fn serve(
    listener: tokio::net::TcpListener,
    app: http::App,
    stop: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<()> {
    let shared = app.shared.clone();
    let router = http::router(app);
    axum::serve(
        listener,
        router.into_make_service_with_connect_info::<SocketAddr>(),
    )
    .with_graceful_shutdown(stop)
    .await?;
    shared.quit.store(true, Ordering::Relaxed);
    Ok(())
}

/// `hil console`: serves the page for `rig` until SIGINT or SIGTERM.
pub fn run(rig: &str, args: ConsoleArgs) -> Result<i32> {
    let token = token(&args)?;
    if !args.bind.is_loopback() && token.is_none() {
        bail!(
            "--bind {} lets other machines in: give --token or --token-file too",
            args.bind
        );
    }
    let rt_cpu = args.rt_cpu.or_else(|| {
        hil_daemon::config::DaemonConfig::parse(
            hil_daemon::config::DEFAULT_DAEMON_CONFIG,
            "built-in default",
        )
        .ok()
        .map(|c| c.realtime.cpu)
    });
    hil_rt::leave_rt_core(rt_cpu);
    let experiments = args.experiments.clone().unwrap_or_else(|| {
        let e = PathBuf::from("experiments");
        if e.is_dir() {
            e
        } else {
            PathBuf::from("examples")
        }
    });
    let stop = hil_rt::shutdown::install()?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .on_thread_start(move || hil_rt::leave_rt_core(rt_cpu))
        .build()?;
    let settings = Settings {
        rig: rig.to_owned(),
        token: token.clone(),
        read_only: args.read_only,
        runs_dir: args.runs.clone(),
        experiments_dir: experiments,
    };
    runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind((args.bind, args.port))
            .await
            .with_context(|| format!("listening on {}:{}", args.bind, args.port))?;
        let addr = listener.local_addr()?;
        let app = app(settings, rt_cpu)?;
        let host = match addr {
            SocketAddr::V6(a) => format!("[{}]:{}", a.ip(), a.port()),
            SocketAddr::V4(a) => a.to_string(),
        };
        let q = token.map(|t| format!("?token={t}")).unwrap_or_default();
        println!("hil console: rig {rig} at http://{host}/{q}");
        use std::io::Write;
        let _ = std::io::stdout().flush();
        serve(listener, app, async move {
            while !stop.load(Ordering::Relaxed) {
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        })
        .await
    })?;
    Ok(0)
}
