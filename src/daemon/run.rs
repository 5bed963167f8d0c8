//! `hcm-gateway run`: the daemon. Loads and checks the configuration,
//! locks the UMAC and the socket against a second daemon (`lock`), starts
//! the link supervisor, the real-time loop with the configured controller,
//! the operator socket and, when `[opcua]` enables it, the OPC UA server;
//! tells systemd READY=1 once the socket listens,
//! STATUS= on every state change and WATCHDOG=1 while the loop cycles. On
//! SIGTERM or SIGINT it refuses every call but the safe ones, stops the
//! drives (a controlled stop, then the amplifiers off; an emergency stop if
//! that does not finish) and exits 0.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Args;

use super::assembly::Gateway;
use super::cycle::Trajectory;
use super::mechanism::{MechanismController, ModelTrajectory};
use crate::config::Config;
use crate::notify::{self, Notifier, StatusReporter};
use crate::operator::{Call, CoreHandle, OperatorServer, ServerSettings};

/// `hcm-gateway run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// The configuration file.
    #[arg(long, default_value = "/etc/hcm-gateway/hcm-gateway.toml")]
    pub config: PathBuf,
    /// Override `umac.address` (IP:port).
    #[arg(long)]
    pub umac: Option<String>,
    /// Override `operator.socket_path`.
    #[arg(long)]
    pub socket: Option<PathBuf>,
    /// Enable the OPC UA server (`[opcua]`) on this endpoint,
    /// `opc.tcp://HOST:PORT/PATH`.
    #[arg(long, value_name = "ENDPOINT")]
    pub opcua: Option<String>,
}

/// Why the daemon could not start.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// One or more trajectory files failed to load: every one's errors.
    #[error("{0}")]
    Trajectories(String),
    #[error("controller: {0}")]
    Controller(String),
    #[error(transparent)]
    Operator(#[from] crate::operator::OperatorError),
    #[error(transparent)]
    Opcua(#[from] crate::opcua::OpcuaError),
    #[error(transparent)]
    Locked(#[from] super::lock::LockError),
    #[error("cannot start: {0}")]
    Start(#[from] std::io::Error),
}

/// Runs the daemon until SIGTERM/SIGINT.
pub fn run(args: RunArgs) -> ExitCode {
    match start_and_serve(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("hcm-gateway run: {e}");
            ExitCode::FAILURE
        }
    }
}

fn load(args: &RunArgs) -> Result<Config, RunError> {
    let mut config = Config::load(&args.config)?;
    if let Some(a) = &args.umac {
        config.umac.address = a.clone();
    }
    if let Some(s) = &args.socket {
        config.operator.socket_path = s.clone();
    }
    if let Some(endpoint) = &args.opcua {
        config.opcua.enabled = true;
        config.opcua.endpoint = endpoint.clone();
    }
    config.validate(&args.config)?;
    Ok(config)
}

/// Every trajectory file `[trajectories]` names, read for the configured
/// mechanism in the table's order; on failure every failing file's errors,
/// one block per file (`trajectory `NAME` (key `trajectories.NAME`): …`),
/// so `run` and `check-config` report them all at once.
pub fn load_trajectories(config: &Config) -> Result<Vec<hcm_model::Trajectory>, String> {
    let mut loaded = Vec::new();
    let mut errors = Vec::new();
    for (name, file) in &config.trajectories {
        match hcm_model::Trajectory::from_file(file, config.mechanism()) {
            Ok(t) => loaded.push(t),
            Err(e) => errors.push(format!(
                "trajectory `{name}` (key `trajectories.{name}`): {e}"
            )),
        }
    }
    if errors.is_empty() {
        Ok(loaded)
    } else {
        Err(errors.join("\n"))
    }
}

fn start_and_serve(args: RunArgs) -> Result<(), RunError> {
    let config = load(&args)?;
    // Before any UMAC traffic: one daemon per UMAC and per socket. Held
    // until the process ends.
    let _locks = super::lock::lock(&config.operator.socket_path, &config.umac.address)?;
    let trajectories: Vec<Box<dyn Trajectory>> = load_trajectories(&config)
        .map_err(RunError::Trajectories)?
        .into_iter()
        .map(|t| Box::new(ModelTrajectory(t)) as Box<dyn Trajectory>)
        .collect();
    let controller = MechanismController::configured(&config)
        .map_err(|e| RunError::Controller(e.to_string()))?;
    let factory = MechanismController::configured_factory(&config);
    let gateway = Gateway::start(&config, Box::new(controller), trajectories, factory)?;

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let result = runtime.block_on(serve(&config, &gateway));
    gateway.stop();
    result
}

async fn serve(config: &Config, gateway: &Gateway) -> Result<(), RunError> {
    // Listening before the operator socket is: a client that sees the
    // socket finds the OPC UA endpoint too.
    let opcua = if config.opcua.enabled {
        Some(
            crate::opcua::OpcuaServer::start(
                &config.opcua,
                &config.axes,
                gateway.core.clone(),
                gateway.telemetry.clone(),
            )
            .await?,
        )
    } else {
        None
    };
    let server = OperatorServer::bind(
        ServerSettings::from(&config.operator),
        gateway.core.clone(),
        gateway.telemetry.clone(),
    )?;
    let notifier = Arc::new(Notifier::from_env());
    tracing::info!(socket = %server.path().display(), umac = %config.umac.address, "hcm-gateway running");
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let server_task = tokio::spawn(server.serve(async {
        let _ = stop_rx.await;
    }));
    notifier.ready("operator socket listening");

    let watchdog = notify::watchdog_interval_from_env().map(|interval| {
        tokio::spawn(notify::feed_watchdog(
            notifier.clone(),
            gateway.shared.clone(),
            interval,
        ))
    });
    let status = tokio::spawn(report_status(notifier.clone(), gateway.core.clone()));

    wait_for_signal().await;
    // Before the stop: a client's `enable` or `run` must not undo it.
    gateway.core.begin_shutdown();
    tracing::info!(
        "stopping: bringing the drives to a safe stop; only safe calls are answered now"
    );
    notifier.stopping();
    safe_stop(&gateway.core).await;
    if let Some(server) = opcua {
        server.stop().await;
    }
    status.abort();
    if let Some(w) = watchdog {
        w.abort();
    }
    let _ = stop_tx.send(());
    let _ = server_task.await;
    Ok(())
}

async fn wait_for_signal() {
    use tokio::signal::unix::{signal, SignalKind};
    match (
        signal(SignalKind::terminate()),
        signal(SignalKind::interrupt()),
    ) {
        (Ok(mut term), Ok(mut int)) => {
            tokio::select! {
                _ = term.recv() => {}
                _ = int.recv() => {}
            }
        }
        _ => {
            tracing::warn!("cannot install signal handlers; stopping on Ctrl-C only");
            let _ = tokio::signal::ctrl_c().await;
        }
    }
}

/// A controlled stop if moving, then amplifiers off; an emergency stop if
/// the ramp does not end in time.
async fn safe_stop(core: &CoreHandle) {
    let _ = core.call(Call::Stop).await;
    let end = Instant::now() + Duration::from_secs(3);
    // A core that no longer answers has no motion to wait for.
    while core.status().await.is_ok_and(|s| s.in_motion()) {
        if Instant::now() > end {
            tracing::error!("the controlled stop did not finish in 3 s; emergency stop");
            let _ = core.call(Call::EStop).await;
            return;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let _ = core.call(Call::Disable).await;
}

/// STATUS= whenever the state, the fault or the link changes.
async fn report_status(notifier: Arc<Notifier>, core: CoreHandle) {
    let mut reporter = StatusReporter::default();
    loop {
        if let Ok(s) = core.status().await {
            let text = s.line();
            if reporter.update(&notifier, &text) {
                tracing::info!("{text}");
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}
