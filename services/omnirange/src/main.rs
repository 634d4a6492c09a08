//! The `omnirange` command line.

use std::process::ExitCode;

fn main() -> ExitCode {
    omnirange::init_tracing();
    match omnirange::run_cli(std::env::args_os()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}
