//! Log output through `tracing`: coloured and readable on a terminal, one
//! plain line per event (no ANSI) under systemd's journal.

use std::io::IsTerminal;

/// How log lines are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// `journal` when started by systemd (JOURNAL_STREAM set), else `terminal`.
    Auto,
    /// Human-readable, with colours when stderr is a terminal.
    Terminal,
    /// One line per event, no colours, no timestamp (the journal adds it).
    Journal,
}

impl LogFormat {
    /// Resolves `Auto` from the environment.
    pub fn resolve(self) -> LogFormat {
        match self {
            LogFormat::Auto if std::env::var_os("JOURNAL_STREAM").is_some() => LogFormat::Journal,
            LogFormat::Auto => LogFormat::Terminal,
            other => other,
        }
    }
}

/// Installs the global subscriber. The filter comes from `RUST_LOG`, default
/// `info`. Calling it twice keeps the first subscriber.
pub fn init(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    let result = match format.resolve() {
        LogFormat::Journal => builder
            .with_ansi(false)
            .without_time()
            .with_target(true)
            .try_init(),
        _ => builder
            .with_ansi(std::io::stderr().is_terminal())
            .try_init(),
    };
    // A second call (tests) leaves the first subscriber in place.
    drop(result);
}
