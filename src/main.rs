//! The `quatrace` command: parse, run, exit code (all logic lives in the library's `cli`).

fn main() {
    std::process::exit(quatrace::cli::main());
}
