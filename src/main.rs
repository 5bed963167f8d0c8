//! The `hcm-gateway` binary: command-line entry point.

use clap::Parser;

/// Host-PC daemon of the hybrid conveying mechanism.
#[derive(Debug, Parser)]
#[command(name = "hcm-gateway", version, about)]
struct Cli {}

fn main() {
    let _cli = Cli::parse();
    eprintln!("hcm-gateway: no subcommand is built yet; see README.md");
    std::process::exit(2);
}
