//! The `hcm-gateway` binary: a clap subcommand per job, each dispatching into
//! its library module.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use hcm_gateway::commands;
use hcm_gateway::ctl;
use hcm_gateway::logging::{self, LogFormat};

/// Host-PC daemon of the hybrid conveying mechanism.
#[derive(Debug, Parser)]
#[command(name = "hcm-gateway", version, about)]
struct Cli {
    /// Log format: auto picks `journal` under systemd (JOURNAL_STREAM set).
    #[arg(long, global = true, value_enum, default_value = "auto")]
    log_format: LogFormat,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the paper's simulation case offline and print the RMSE per joint.
    Simulate(commands::simulate::SimulateArgs),
    /// Validate a configuration file: prints OK, or every problem and exits 1.
    CheckConfig {
        /// The TOML file to check.
        file: PathBuf,
    },
    /// Talk to a running daemon over its operator socket.
    Ctl(ctl::CtlArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    logging::init(cli.log_format);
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
        Command::CheckConfig { file } => check_config(&file),
        Command::Ctl(args) => ctl::run(args),
    }
}

fn check_config(file: &std::path::Path) -> ExitCode {
    match hcm_gateway::config::Config::load(file) {
        Ok(_) => {
            println!("{}: OK", file.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{e}");
            ExitCode::FAILURE
        }
    }
}
