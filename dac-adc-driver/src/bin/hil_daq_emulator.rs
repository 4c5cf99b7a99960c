//! `hil-daq-emulator`: see [`hil_daq::emulator::app`].
fn main() {
    std::process::exit(hil_daq::emulator::app::main_from(
        std::env::args_os().collect(),
    ));
}
