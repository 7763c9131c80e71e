//! The `trackletmapper` command line: one subcommand per pipeline stage (each in
//! `src/cli/`), plus `demo`, which runs all of them on the built-in synthetic city.
//!
//! A user error ends the process with exit status 1 and one line on stderr, `error: ` and
//! the error's causes, outermost first; the backtrace only when asked for
//! (RUST_BACKTRACE / RUST_LIB_BACKTRACE). Argument errors are clap's (status 2, with the
//! usage).

mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    match cli::Cli::parse().run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", one_line(&e));
            if e.backtrace().status() == std::backtrace::BacktraceStatus::Captured {
                eprintln!("{}", e.backtrace());
            }
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes on one line. A cause that the message before it already ends
/// with (a library error that quotes its source) is not repeated.
fn one_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !line.is_empty() && line.ends_with(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line.replace(['\r', '\n'], " ")
}

#[cfg(test)]
mod tests {
    use super::one_line;
    use anyhow::Context;

    #[test]
    fn causes_follow_outermost_first_without_repeats() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let quoting = anyhow::Error::new(io).context("rec/calibration.toml: no such file");
        let e = Err::<(), _>(quoting).context("opening rec").unwrap_err();
        assert_eq!(
            one_line(&e),
            "opening rec: rec/calibration.toml: no such file"
        );
    }

    #[test]
    fn a_message_with_newlines_stays_on_one_line() {
        let e = anyhow::anyhow!("first\nsecond");
        assert_eq!(one_line(&e), "first second");
    }
}
