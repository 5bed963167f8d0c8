//! The `sim-umac` binary: serves the simulated UMAC over TCP until SIGINT or
//! SIGTERM. With port 0 the first line of stdout is `listening on ADDR`.

use clap::Parser;
use sim_umac::{SimConfig, TimingMode};
use std::io::Write;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

/// A fake Delta Tau UMAC answering the PMAC Ethernet protocol from a physics
/// simulation of the hybrid conveying mechanism.
#[derive(Debug, Parser)]
#[command(name = "sim-umac", version)]
struct Args {
    /// Address to listen on (default: the configuration's, 127.0.0.1:1025).
    #[arg(long, value_name = "ADDR")]
    listen: Option<SocketAddr>,
    /// Configuration file (default: the shipped config/sim-umac.toml).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// realtime: the servo clock runs on wall time; lockstep: time advances
    /// only on the sim-only command `SIM STEP n`.
    #[arg(long, value_name = "MODE")]
    timing: Option<TimingMode>,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let args = Args::parse();
    let mut config = match &args.config {
        Some(path) => match SimConfig::from_file(path) {
            Ok(c) => c,
            Err(e) => {
                eprintln!("sim-umac: {e}");
                return ExitCode::from(2);
            }
        },
        None => SimConfig::shipped(),
    };
    if let Some(listen) = args.listen {
        config.file.server.listen = listen;
    }
    if let Some(timing) = args.timing {
        config.file.timing.mode = timing;
    }
    // Watch the signals before anyone can learn the address and send one.
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("sim-umac: cannot start the signal runtime: {e}");
            return ExitCode::from(1);
        }
    };
    let signals = runtime.block_on(async { Signals::install() });
    let mut signals = match signals {
        Ok(s) => s,
        Err(e) => {
            eprintln!("sim-umac: cannot watch SIGINT/SIGTERM: {e}");
            return ExitCode::from(1);
        }
    };
    let sim = match sim_umac::spawn(config) {
        Ok(sim) => sim,
        Err(e) => {
            eprintln!("sim-umac: {e}");
            return ExitCode::from(1);
        }
    };
    println!("listening on {}", sim.local_addr());
    let _ = std::io::stdout().flush();
    let signal = runtime.block_on(signals.next());
    tracing::info!(signal, "shutting down");
    sim.shutdown();
    ExitCode::SUCCESS
}

/// SIGINT and SIGTERM, registered at creation.
struct Signals {
    interrupt: tokio::signal::unix::Signal,
    terminate: tokio::signal::unix::Signal,
}

impl Signals {
    /// Register both handlers (inside a runtime).
    fn install() -> std::io::Result<Self> {
        use tokio::signal::unix::{signal, SignalKind};
        Ok(Self {
            interrupt: signal(SignalKind::interrupt())?,
            terminate: signal(SignalKind::terminate())?,
        })
    }

    /// Wait for either; returns the signal's name.
    async fn next(&mut self) -> &'static str {
        tokio::select! {
            _ = self.interrupt.recv() => "SIGINT",
            _ = self.terminate.recv() => "SIGTERM",
        }
    }
}
