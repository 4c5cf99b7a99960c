//! `hil-plant-sim`: see [`hil_plant_sim::app`].
fn main() {
    std::process::exit(hil_plant_sim::app::main_from(std::env::args_os().collect()));
}
