//! `hil`: see [`hil_cli`].
fn main() {
    hil_cli::main()
}
