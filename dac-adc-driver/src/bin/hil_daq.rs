//! `hil-daq`: see [`hil_daq::app`].
fn main() {
    std::process::exit(hil_daq::app::main_from(std::env::args_os().collect()));
}
