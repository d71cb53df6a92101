//! The `fragflow` command line.

mod cli;

use clap::Parser;

fn main() -> anyhow::Result<()> {
    fragflow::models::keep_freed_memory();
    cli::Cli::parse().run()
}
