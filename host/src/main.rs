//! The `trackletmapper` command line: one subcommand per pipeline stage (each in
//! `src/cli/`), plus `demo`, which runs all of them on the built-in synthetic city.

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    match cli::Cli::parse().run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line for a person: the error and its causes, outermost first. The
            // backtrace only when asked for (RUST_BACKTRACE / RUST_LIB_BACKTRACE).
            eprintln!("error: {e:#}");
            if e.backtrace().status() == std::backtrace::BacktraceStatus::Captured {
                eprintln!("{}", e.backtrace());
            }
            ExitCode::FAILURE
        }
    }
}
