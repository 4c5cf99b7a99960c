//! `hil-daemon`: see [`hil_daemon::app`].
fn main() {
    std::process::exit(hil_daemon::app::main_from(std::env::args_os().collect()));
}
