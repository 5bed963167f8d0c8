//! The `hcm-gateway` binary: command-line entry point. Each subcommand lives
//! in its own module under `hcm_gateway::commands`.

use std::io::Write;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use hcm_gateway::commands;

/// Host-PC daemon of the hybrid conveying mechanism.
#[derive(Debug, Parser)]
#[command(name = "hcm-gateway", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the paper's simulation case offline and print the RMSE per joint.
    Simulate(commands::simulate::SimulateArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    match cli.command {
        Command::Simulate(args) => match commands::simulate::execute(&args) {
            Ok(report) => {
                // A closed pipe (`| head`) is not an error worth a panic.
                let mut stdout = std::io::stdout().lock();
                let _ = writeln!(stdout, "{report}");
                ExitCode::SUCCESS
            }
            Err(error) => {
                eprintln!("hcm-gateway simulate: {error}");
                ExitCode::FAILURE
            }
        },
    }
}
