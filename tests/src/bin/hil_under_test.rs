//! The `hil` program, built as a binary of the test package.
fn main() {
    hil_cli::main()
}
