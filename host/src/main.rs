//! The `trackletmapper` command line: one subcommand per pipeline stage (each in
//! `src/cli/`), plus `demo`, which runs all of them on the built-in synthetic city.

mod cli;

use clap::Parser;

fn main() -> anyhow::Result<()> {
    cli::Cli::parse().run()
}
