//! The `sim-umac` binary: serves the simulated UMAC over TCP.

fn main() {
    eprintln!("sim-umac: the TCP server is not built yet (see issue 4)");
    std::process::exit(2);
}
