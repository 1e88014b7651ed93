//! `ctin-exp`: parse the command line, call the library, print the error, exit with a documented
//! code (see `ctin-exp --help`). Every error's message already carries its causes and paths.

use clap::Parser;

fn main() {
    // Before any thread starts (see the module); on another C library it changes nothing.
    ctin_exp::allocator::keep_freed_memory();
    // A forced vector path this CPU lacks would die of an illegal instruction mid-run: refused
    // here, as the input error it is (exit 2).
    if let Err(error) = ctin_exp::model::kernels::vector::requested_path() {
        eprintln!("error: {error}");
        std::process::exit(2);
    }
    let cli = ctin_exp::cli::Cli::parse();
    if let Err(error) = ctin_exp::commands::run(cli) {
        eprintln!("error: {error}");
        std::process::exit(error.exit_code());
    }
}
