fn main() {
    hil_jitter::app::main();
}
