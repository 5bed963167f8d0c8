//! Measures the realtime servo clock's achieved rate: runs sim-umac in
//! realtime timing for a few seconds (with a client polling it over TCP, as
//! a host would) and prints the rate against the configured one.
//!
//! `cargo run --release -p sim-umac --example realtime_rate -- [seconds] [servo_hz]`

use std::io::{Read, Write};
use std::time::{Duration, Instant};

fn main() {
    let mut args = std::env::args().skip(1);
    let seconds: f64 = args.next().and_then(|a| a.parse().ok()).unwrap_or(5.0);
    let servo_hz: Option<f64> = args.next().and_then(|a| a.parse().ok());
    let mut config = sim_umac::SimConfig::default();
    config.file.server.listen = "127.0.0.1:0".parse().expect("address");
    config.file.timing.servo_hz = servo_hz;
    let sim = sim_umac::spawn(config).expect("sim-umac starts");
    let period = sim.machine().lock().expect("machine").servo_period();
    let mut s = std::net::TcpStream::connect(sim.local_addr()).expect("connect");
    let text = b"I3=2 M101 M201 M301 M401 M501 M601 M701 M801";
    let mut packet = vec![0x40, 0xBF, 0, 0, 0, 0, 0, text.len() as u8];
    packet.extend_from_slice(text);
    let start = Instant::now();
    let mut polls = 0u64;
    let mut buf = [0u8; 256];
    while start.elapsed() < Duration::from_secs_f64(seconds) {
        s.write_all(&packet).expect("send");
        let _ = s.read(&mut buf).expect("reply");
        polls += 1;
        std::thread::sleep(Duration::from_millis(1));
    }
    let stats = sim.clock_stats();
    let want = 1.0 / period;
    println!(
        "configured {want:.2} Hz, achieved {:.2} Hz ({:+.4} %) over {:.2} s: {} cycles, {} late, {} resyncs; {polls} polls",
        stats.rate(),
        (stats.rate() / want - 1.0) * 100.0,
        stats.elapsed,
        stats.cycles,
        stats.late_cycles,
        stats.resyncs,
    );
    sim.shutdown();
}
