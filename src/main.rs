//! The `fragflow` command line.

mod cli;

use clap::Parser;

fn main() -> anyhow::Result<()> {
    fragflow::runtime::keep_freed_memory();
    cli::Cli::parse().run()
}
