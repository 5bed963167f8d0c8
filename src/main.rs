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
    /// Read-only commissioning of a controller: identity, timing,
    /// handshake, DPRAM, the slots the set-up would use, round trips and
    /// the mode, rate and deadline they recommend. Writes nothing.
    Probe(commands::probe::ProbeArgs),
    /// Validate a configuration file: prints OK, or every problem and exits 1.
    CheckConfig {
        /// The TOML file to check.
        file: PathBuf,
    },
    /// Run the daemon: UMAC link, real-time loop, operator socket.
    Run(hcm_gateway::daemon::run::RunArgs),
    /// Talk to a running daemon over its operator socket.
    Ctl(ctl::CtlArgs),
    /// Run one dip with the shipped law (ABSMC+NDO2) against a sim-umac started in-process.
    Demo(commands::demo::DemoArgs),
    /// Run the paper's simulation case offline and print the RMSE per joint.
    Simulate(commands::simulate::SimulateArgs),
    /// The paper's cases over the wire against sim-umac in lockstep: Table 3
    /// beside the paper and `simulate`, and Figs. 3–7.
    Paper(commands::paper::PaperArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    logging::init(cli.log_format);
    match cli.command {
        Command::CheckConfig { file } => check_config(&file),
        Command::Probe(args) => probe(&args),
        Command::Run(args) => hcm_gateway::daemon::run::run(args),
        Command::Ctl(args) => ctl::run(args),
        Command::Demo(args) => demo(&args),
        Command::Paper(args) => paper(&args),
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

/// Prints `report` as one line of JSON or as its text (a closed pipe,
/// `| head`, is not an error worth a panic).
fn print_report<R: serde::Serialize + std::fmt::Display>(report: &R, json: bool) {
    let mut stdout = std::io::stdout().lock();
    let _ = if json {
        writeln!(
            stdout,
            "{}",
            serde_json::to_string(report).unwrap_or_default()
        )
    } else {
        writeln!(stdout, "{}", report.to_string().trim_end())
    };
}

fn probe(args: &commands::probe::ProbeArgs) -> ExitCode {
    match commands::probe::execute(args) {
        Ok(report) => {
            print_report(&report, args.json);
            if report.stopped.is_some() {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(error) => {
            eprintln!("hcm-gateway probe: {error}");
            ExitCode::FAILURE
        }
    }
}

fn demo(args: &commands::demo::DemoArgs) -> ExitCode {
    match commands::demo::execute(args) {
        Ok(summary) => {
            print_report(&summary, args.json);
            if summary.faults.is_empty() {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            }
        }
        Err(error) => {
            eprintln!("hcm-gateway demo: {error}");
            ExitCode::FAILURE
        }
    }
}

fn paper(args: &commands::paper::PaperArgs) -> ExitCode {
    match commands::paper::execute(args) {
        Ok(report) => {
            let mut stdout = std::io::stdout().lock();
            let _ = if args.json {
                writeln!(stdout, "{}", report.to_json())
            } else {
                writeln!(stdout, "{report}")
            };
            ExitCode::SUCCESS
        }
        Err(error) => {
            eprintln!("hcm-gateway paper: {error}");
            ExitCode::FAILURE
        }
    }
}

/// Checks the configuration and every trajectory file it names, as `run`
/// reads them; every trajectory's errors are reported, not only the first
/// file's.
fn check_config(file: &std::path::Path) -> ExitCode {
    let config = match hcm_gateway::config::Config::load(file) {
        Ok(config) => config,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    if let Err(errors) = hcm_gateway::daemon::run::load_trajectories(&config) {
        eprintln!("{errors}");
        return ExitCode::FAILURE;
    }
    println!("{}: OK", file.display());
    ExitCode::SUCCESS
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// Every subcommand and every argument of every subcommand says what it
    /// is for in `--help`.
    #[test]
    fn every_command_and_argument_has_help() {
        fn walk(cmd: &clap::Command, path: &str, missing: &mut Vec<String>) {
            let path = format!("{path} {}", cmd.get_name());
            if cmd.get_about().is_none() {
                missing.push(format!("{path}: no about"));
            }
            for arg in cmd.get_arguments() {
                let id = arg.get_id().as_str();
                if id != "help" && id != "version" && arg.get_help().is_none() {
                    missing.push(format!("{path}: argument `{id}` has no help"));
                }
            }
            for sub in cmd.get_subcommands() {
                walk(sub, &path, missing);
            }
        }
        let mut missing = Vec::new();
        walk(&Cli::command(), "", &mut missing);
        assert!(missing.is_empty(), "{}", missing.join("\n"));
    }
}
