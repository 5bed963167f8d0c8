//! Over-the-wire benchmarks of the gateway against sim-umac on loopback
//! (not criterion: these are long real-time runs, measured by the loop's own
//! allocation-free histograms). `cargo bench --bench link -- <what> [secs]`:
//!
//! - `rate [secs] [ascii|dpram]`: steps the control rate up (1, 2, 2.26, 3,
//!   4, 5 kHz) and reports whether each ran `secs` (10) seconds holding
//!   position with no overrun and no fault, in the cyclic mode given (both,
//!   one after the other, without one).
//! - `timing [secs]`: 1 kHz and 2 kHz for `secs` (60) seconds each, without
//!   and with a busy-loop thread on the other core (loop pinned to CPU 1,
//!   load on CPU 0): wake latency and period p50/p99/p99.9/max.
//! - `echo [n]`: `n` (20000) cyclic exchanges (the daemon's `AsciiCycle`)
//!   against sim-umac and, in the same run, a bare TCP echo on loopback of
//!   the same request and reply sizes; the ratio of the medians; then the
//!   same for the dpram exchange (`LinkCycle` in dpram mode: SETMEM and
//!   GETMEM) against an echo of the same two round trips.
//!
//! - `turbo [secs]`: ascii and dpram at 1, 2 and 2.26 kHz, `secs` (20)
//!   seconds each holding position, against sim-umac in realtime timing
//!   under its Turbo PMAC task model (`timing.model = "turbo"`, the shipped
//!   default): overruns and exchange p50/p99/max per run, with the load
//!   average before and after, as a markdown table (docs/performance.md).
//!
//! With no argument, `echo`, `rate` and `timing` with their defaults.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use hcm_gateway::config::{CyclicMode, AXES};
use hcm_gateway::harness::{SessionOptions, SimSession};
use hcm_gateway::link::{establish, AsciiCycle, CycleOutcome, LinkCycle, LinkOutputs};
use hcm_gateway::operator::Call;
use hcm_gateway::rt::{Histogram, Percentiles, TimingSummary};

fn us(ns: u64) -> f64 {
    ns as f64 / 1000.0
}

fn row(name: &str, p: &Percentiles) -> String {
    format!(
        "{name:<14} n={:<8} p50 {:>8.1} µs  p99 {:>8.1} µs  p99.9 {:>8.1} µs  max {:>8.1} µs",
        p.count,
        us(p.p50_ns),
        us(p.p99_ns),
        us(p.p999_ns),
        us(p.max_ns)
    )
}

/// Holds position at `rate` for `secs` in `mode`; the loop's timing and the
/// final state.
fn hold(
    rate: u32,
    secs: f64,
    core: Option<usize>,
    mode: CyclicMode,
) -> (TimingSummary, String, u64) {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("tokio runtime");
    runtime.block_on(async {
        let period_us = 1_000_000 / u64::from(rate);
        let options = SessionOptions {
            rate_hz: Some(rate),
            // The reply must arrive within 60 % of the period.
            exchange_deadline_us: Some(period_us * 6 / 10),
            core,
            cyclic_mode: Some(mode),
            ..SessionOptions::default()
        };
        let session = SimSession::start(&options).expect("demo session");
        session
            .wait_idle(Duration::from_secs(10))
            .await
            .expect("gateway idle");
        session.call("enable", Call::Enable).await.expect("enable");
        let before = session.timing().await.expect("stats");
        tokio::time::sleep(Duration::from_secs_f64(secs)).await;
        let timing = session.timing().await.expect("stats");
        let status = session.status().await.expect("status");
        let state = match &status.fault {
            Some(f) => format!("fault: {f}"),
            None => status.state.to_string(),
        };
        session.shutdown().await;
        (timing, state, timing.overruns - before.overruns)
    })
}

fn rate(secs: f64, mode: CyclicMode) {
    let name = mode.name();
    println!("== rate: highest control rate held {secs} s without an overrun ({name} mode)");
    let mut best = None;
    for rate in [1000, 2000, 2260, 3000, 4000, 5000] {
        let (t, state, overruns) = hold(rate, secs, None, mode);
        let ok = overruns == 0 && state == "enabled";
        println!(
            "{rate:>5} Hz: {}  overruns while enabled {overruns}, state {state}; exchange p99 {:.1} µs max {:.1} µs, period max {:.1} µs",
            if ok { "PASS" } else { "FAIL" },
            us(t.exchange.p99_ns),
            us(t.exchange.max_ns),
            us(t.period.max_ns)
        );
        if ok {
            best = Some(rate);
        }
    }
    match best {
        Some(r) => println!("highest passing rate: {r} Hz"),
        None => println!("no rate passed"),
    }
}

fn timing(secs: f64) {
    println!("== timing: {secs} s per run, loop pinned to CPU 1");
    for rate in [1000, 2000] {
        for loaded in [false, true] {
            let stop = Arc::new(AtomicBool::new(false));
            let load = loaded.then(|| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    core_affinity::set_for_current(core_affinity::CoreId { id: 0 });
                    let mut x = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        x = std::hint::black_box(
                            x.wrapping_mul(6364136223846793005).wrapping_add(1),
                        );
                    }
                })
            });
            let (t, state, overruns) = hold(rate, secs, Some(1), CyclicMode::Ascii);
            stop.store(true, Ordering::Relaxed);
            if let Some(l) = load {
                let _ = l.join();
            }
            println!(
                "-- {rate} Hz, {}: state {state}, overruns {overruns} (total {}, skipped {})",
                if loaded {
                    "busy loop on CPU 0"
                } else {
                    "no extra load"
                },
                t.overruns,
                t.skipped_periods
            );
            println!("{}", row("wake latency", &t.wake_latency));
            println!("{}", row("period", &t.period));
            println!("{}", row("exchange", &t.exchange));
            println!("{}", row("compute", &t.compute));
        }
    }
}

/// The 1-minute load average now (`/proc/loadavg`).
fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "?".into())
}

fn turbo(secs: f64) {
    let timing = sim_umac::SimConfig::shipped().file.timing;
    println!(
        "== turbo: {secs} s per run holding position; sim-umac realtime, task model {:?}, \
         servo {:?} Hz (None: from I10), costs {:?}",
        timing.model, timing.servo_hz, timing.turbo
    );
    println!(
        "| mode | rate | deadline | state | overruns | skipped | exchange p50 | p99 | max | load avg before/after |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for mode in [CyclicMode::Ascii, CyclicMode::Dpram] {
        for rate in [1000, 2000, 2260] {
            let before = load_average();
            let (t, state, overruns) = hold(rate, secs, None, mode);
            println!(
                "| {} | {rate} Hz | {} µs | {state} | {overruns} | {} | {:.0} µs | {:.0} µs | {:.0} µs | {before} / {} |",
                mode.name(),
                1_000_000 / u64::from(rate) * 6 / 10,
                t.skipped_periods,
                us(t.exchange.p50_ns),
                us(t.exchange.p99_ns),
                us(t.exchange.max_ns),
                load_average()
            );
        }
    }
}

/// A loopback server that, for each (request, reply) size pair in turn,
/// reads `request` bytes and answers `reply` bytes, round and round.
fn echo_server(sizes: Vec<(usize, usize)>) -> SocketAddr {
    let listener = TcpListener::bind("127.0.0.1:0").expect("bind");
    let addr = listener.local_addr().expect("addr");
    std::thread::spawn(move || {
        if let Ok((mut s, _)) = listener.accept() {
            let _ = s.set_nodelay(true);
            let mut buf = vec![0u8; sizes.iter().map(|p| p.0).max().unwrap_or(0)];
            let answer = vec![b'0'; sizes.iter().map(|p| p.1).max().unwrap_or(0)];
            'serve: loop {
                for &(request, reply) in &sizes {
                    if s.read_exact(&mut buf[..request]).is_err()
                        || s.write_all(&answer[..reply]).is_err()
                    {
                        break 'serve;
                    }
                }
            }
        }
    });
    addr
}

/// The ratio lines of one exchange-versus-echo comparison.
fn report(what: &str, exchange: &Histogram, tcp: &Histogram) {
    let (e, t) = (exchange.summary(), tcp.summary());
    println!("{}", row(what, &e));
    println!("{}", row("bare TCP echo", &t));
    println!(
        "ratio exchange/echo: p50 {:.2}, p99 {:.2}, mean {:.2}",
        e.p50_ns as f64 / t.p50_ns.max(1) as f64,
        e.p99_ns as f64 / t.p99_ns.max(1) as f64,
        e.mean_ns as f64 / t.mean_ns.max(1) as f64
    );
}

/// The dpram exchange (SETMEM of the 36-byte output block, GETMEM of the
/// 104-byte feedback block: two round trips) against a bare TCP echo of the
/// same two packet sizes, interleaved.
fn echo_dpram(n: usize) {
    println!("== echo (dpram): {n} exchanges (SETMEM 44 B -> 1 B, GETMEM 8 B -> 104 B) vs a bare TCP echo of the same two round trips");
    let mut sim_config = sim_umac::SimConfig::shipped();
    sim_config.file.server.listen = SocketAddr::from(([127, 0, 0, 1], 0));
    sim_config.file.timing.mode = sim_umac::TimingMode::Realtime;
    let sim = sim_umac::spawn(sim_config).expect("sim-umac");
    let mut config = hcm_gateway::harness::embedded_config().expect("config");
    config.umac.address = sim.local_addr().to_string();
    config.umac.cyclic_mode = CyclicMode::Dpram;
    let mut cycle = LinkCycle::new(
        establish(&config.umac, &config.axes, config.period()).expect("link set-up"),
    );
    let outputs = LinkOutputs::default();
    let sizes = vec![(8 + 36, 1), (8, 104)];
    let mut stream = TcpStream::connect(echo_server(sizes.clone())).expect("echo");
    stream.set_nodelay(true).expect("nodelay");
    let mut buf = [0u8; 104];
    let (mut exchange, mut tcp) = (Histogram::new(), Histogram::new());
    for _ in 0..200 {
        let _ = cycle.exchange(&outputs, Instant::now() + Duration::from_secs(1));
    }
    for _ in 0..n {
        let t0 = Instant::now();
        match cycle.exchange(&outputs, Instant::now() + Duration::from_secs(1)) {
            Ok(CycleOutcome::Fresh(_)) => exchange.record(t0.elapsed().as_nanos() as u64),
            other => panic!("dpram exchange: {other:?}"),
        }
        let t0 = Instant::now();
        for &(request, reply) in &sizes {
            stream.write_all(&buf[..request]).expect("echo write");
            stream.read_exact(&mut buf[..reply]).expect("echo read");
        }
        tcp.record(t0.elapsed().as_nanos() as u64);
    }
    report("dpram exchange", &exchange, &tcp);
    sim.shutdown();
}

fn echo(n: usize) {
    println!("== echo: {n} cyclic exchanges vs a bare TCP echo of the same sizes, same run");
    let mut sim_config = sim_umac::SimConfig::shipped();
    sim_config.file.server.listen = SocketAddr::from(([127, 0, 0, 1], 0));
    sim_config.file.timing.mode = sim_umac::TimingMode::Realtime;
    let sim = sim_umac::spawn(sim_config).expect("sim-umac");
    let mut config = hcm_gateway::harness::embedded_config().expect("config");
    config.umac.address = sim.local_addr().to_string();
    let session = establish(&config.umac, &config.axes, config.period()).expect("link set-up");
    // The same line the cycle sends: DAC and enable writes, then queries.
    let mut line = String::new();
    for v in &session.axes {
        line.push_str(&format!("{}=0 {}=0 ", v.dac, v.amp_enable));
    }
    for field in 0..3 {
        for v in &session.axes {
            let name = [&v.encoder, &v.adc, &v.flags][field];
            line.push_str(name);
            line.push(' ');
        }
    }
    let request_len = pmac_protocol::Request::get_response(line.trim_end().as_bytes())
        .expect("request")
        .encoded_len();
    let mut cycle = AsciiCycle::new(session);
    let outputs = LinkOutputs {
        dac: [0; AXES],
        amp_enable: [false; AXES],
    };
    let mut exchange = Histogram::new();
    let mut tcp = Histogram::new();
    // Warm up, and learn the reply size.
    for _ in 0..200 {
        let _ = cycle.exchange(&outputs, Instant::now() + Duration::from_secs(1));
    }
    let reply_len = cycle.connection().reply().len();
    let mut stream = TcpStream::connect(echo_server(vec![(request_len, reply_len)])).expect("echo");
    stream.set_nodelay(true).expect("nodelay");
    let req = vec![b'M'; request_len];
    let mut rep = vec![0u8; reply_len];
    // Interleaved so both see the same machine load.
    for _ in 0..n {
        let t0 = Instant::now();
        match cycle.exchange(&outputs, Instant::now() + Duration::from_secs(1)) {
            Ok(CycleOutcome::Fresh(_)) => exchange.record(t0.elapsed().as_nanos() as u64),
            other => panic!("cyclic exchange: {other:?}"),
        }
        let t0 = Instant::now();
        stream.write_all(&req).expect("echo write");
        stream.read_exact(&mut rep).expect("echo read");
        tcp.record(t0.elapsed().as_nanos() as u64);
    }
    println!("request {request_len} B, reply {reply_len} B");
    report("cyclic exchange", &exchange, &tcp);
    sim.shutdown();
}

fn main() {
    // `cargo bench` passes `--bench`; the rest are ours.
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with("--"))
        .collect();
    let number = |default: f64| {
        args.get(1)
            .and_then(|s| s.parse::<f64>().ok())
            .unwrap_or(default)
    };
    match args.first().map(String::as_str) {
        Some("rate") => {
            let modes = match args.get(2).map(String::as_str) {
                Some("ascii") => vec![CyclicMode::Ascii],
                Some("dpram") => vec![CyclicMode::Dpram],
                _ => vec![CyclicMode::Ascii, CyclicMode::Dpram],
            };
            for mode in modes {
                rate(number(10.0), mode);
            }
        }
        Some("timing") => timing(number(60.0)),
        Some("turbo") => turbo(number(20.0)),
        Some("echo") => {
            echo(number(20000.0) as usize);
            echo_dpram(number(20000.0) as usize);
        }
        None => {
            echo(20000);
            echo_dpram(20000);
            rate(10.0, CyclicMode::Ascii);
            rate(10.0, CyclicMode::Dpram);
            timing(60.0);
        }
        Some(other) => {
            eprintln!(
                "unknown benchmark {other:?}: rate [secs] [ascii|dpram] | timing [secs] | echo [n] | turbo [secs]"
            );
            std::process::exit(2);
        }
    }
}
