//! `hcm-gateway probe --umac ADDR [--json] [--samples N]`: read-only
//! commissioning of a controller before the daemon first runs on it. It
//! reports who answers and whether the configuration accepts it; the servo,
//! RTI and background timing (I10, I8, I7, the servo counter's measured
//! rate); I3, I4, I5, I6; the DPRAM's presence, base and size; every slot
//! the set-up would use and whether it is free (`link::survey`, read
//! only); the round trip of the cyclic ASCII line and of the DPRAM exchange
//! (p50, p99, p99.9, max of N samples) and the mode, rate and exchange
//! deadline it recommends ([`recommend`]).
//!
//! It writes nothing: no I-variable (not even I3/I6: a handshake that is
//! not the gateway's framing is reported and the probe stops there), no
//! M-variable definition (memory is read with `RHX:`/`RHY:`), no SETMEM
//! (the DPRAM exchange's write is timed as a GETMEM of the same bytes),
//! and the cyclic line's assignments are timed as queries of the same
//! variables. Only online reads, FLUSH, READREADY and GETBUFFER are sent.

use std::fmt;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use clap::Args;
use pmac_protocol::ascii::{parse_number, CommandLine};
use pmac_protocol::{Completed, Request};
use serde::Serialize;

use crate::config::{Config, ConfigError, CyclicMode, MAX_RATE_HZ, MIN_RATE_HZ};
use crate::link::dpram::{FEEDBACK_WORDS, OUTPUT_WORDS};
use crate::link::dpram_presence::{self, DpramPresence};
use crate::link::framing::{self, Handshake, WANTED};
use crate::link::slots::{PVar, Slots};
use crate::link::survey::{self, Holding, Plan, Survey};
use crate::link::watchdog::TripLimit;
use crate::link::{AxisVars, Connection, Identity, LinkError, RtiTiming};

/// Arguments of `hcm-gateway probe`.
#[derive(Debug, Args)]
pub struct ProbeArgs {
    /// The controller's `IP:port` (the UMAC's, or a sim-umac's).
    #[arg(long)]
    pub umac: String,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Round trips timed for each exchange (at least 10).
    #[arg(long, default_value_t = 1000)]
    pub samples: usize,
    /// The configuration whose accepted card IDs, DPRAM layout and slots
    /// are checked; default: the shipped one.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Why the probe could not run.
#[derive(Debug, thiserror::Error)]
pub enum ProbeError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("--samples must be at least 10, got {0}")]
    Samples(usize),
    #[error("probe of {address}: {source}")]
    Link {
        address: String,
        #[source]
        source: LinkError,
    },
}

/// Fraction of the control period the recommended exchange deadline may
/// take (the rest is the control law's, the loop's jitter and the reply's
/// hand-over).
pub const EXCHANGE_SHARE: f64 = 0.6;
/// The rates the probe considers, fastest first.
pub const RATES_HZ: [u32; 4] = [2000, 1000, 500, 250];
/// How long the servo counter is watched to measure its rate.
const CLOCK_WINDOW: Duration = Duration::from_millis(200);

/// The probe's findings.
#[derive(Debug, Clone, Serialize)]
pub struct ProbeReport {
    pub address: String,
    /// Always true: the probe sends no write.
    pub wrote_nothing: bool,
    pub handshake: HandshakeReport,
    /// Why the probe stopped early (the rest is then absent).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stopped: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub identity: Option<IdentityReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub timing: Option<TimingReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dpram: Option<DpramReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slots: Option<SlotsReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub round_trip: Option<RoundTrips>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recommendation: Option<Recommendation>,
}

#[derive(Debug, Clone, Serialize)]
pub struct HandshakeReport {
    pub i3: Option<u8>,
    pub i4: Option<u8>,
    pub i5: Option<u32>,
    pub i6: Option<u8>,
    /// I3, I4, I6 are the framing the gateway reads (I3=2 I4=0 I6=1).
    pub as_needed: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct IdentityReport {
    #[serde(flatten)]
    pub identity: Identity,
    pub accepted: bool,
    pub accepted_cids: Vec<u32>,
}

#[derive(Debug, Clone, Serialize)]
pub struct TimingReport {
    pub i10: u32,
    pub i8: u32,
    pub i7: u32,
    /// The servo rate I10 sets (Hz).
    pub servo_hz: f64,
    /// The real-time interrupt: every I8 + 1 servo cycles (Hz).
    pub rti_hz: f64,
    /// The servo counter X:$000000 over [`CLOCK_WINDOW`] (Hz); 0 when it
    /// stood still (a stopped clock, e.g. sim-umac in lockstep).
    pub servo_counter_hz: f64,
    pub servo_counter_window_ms: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct DpramReport {
    pub i24: u32,
    pub i4904: u32,
    pub y3f: u32,
    pub present: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub base: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub words: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub bytes: Option<u32>,
    /// Whether `[umac.dpram]` fits it, or why not.
    pub configured: String,
    #[serde(skip)]
    pub usable: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct SlotsReport {
    /// The cyclic mode the slots are surveyed for (`umac.cyclic_mode`).
    pub mode: &'static str,
    pub free: usize,
    pub own: usize,
    pub foreign: usize,
    /// Whether a set-up would proceed (no slot it writes is foreign).
    pub set_up_would_proceed: bool,
    pub survey: Survey,
}

/// Round-trip times of `samples` exchanges (µs).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Stats {
    pub samples: usize,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p99_9_us: f64,
    pub max_us: f64,
}

impl Stats {
    /// Percentiles (nearest rank) of `times`.
    pub fn of(times: &mut [Duration]) -> Self {
        times.sort_unstable();
        let us = |d: Duration| d.as_nanos() as f64 / 1e3;
        let rank = |p: f64| {
            let n = times.len();
            // Nearest rank: the smallest k with k ≥ p·n (p·n rounded first,
            // so 0.999 · 1000 is rank 999, not 1000).
            let k = (((p * n as f64) * 1e6).round() / 1e6).ceil() as usize;
            let k = k.clamp(1, n);
            us(times[k - 1])
        };
        Self {
            samples: times.len(),
            p50_us: rank(0.5),
            p99_us: rank(0.99),
            p99_9_us: rank(0.999),
            max_us: times.last().map_or(0.0, |d| us(*d)),
        }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct RoundTrips {
    /// The cyclic GETRESPONSE line, its assignments turned into queries of
    /// the same variables.
    pub ascii: Stats,
    /// Its queries.
    pub ascii_queries: usize,
    /// A DPRAM exchange: a GETMEM of the output block (standing in for its
    /// SETMEM) and a GETMEM of the feedback block.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dpram: Option<Stats>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Recommendation {
    /// `umac.cyclic_mode`.
    pub mode: Option<&'static str>,
    /// `rt.rate_hz`.
    pub rate_hz: Option<u32>,
    /// `umac.exchange_deadline_us`.
    pub exchange_deadline_us: Option<u64>,
    /// The rule, in words, with the numbers it used.
    pub reason: String,
    /// dpram recommended at a rate the controller's RTI (PLC 0, the block
    /// mover) is slower than: what to set ([`rti_advice`]).
    pub rti: Option<String>,
}

/// With dpram recommended at `rec.rate_hz`: the I8 advice if the
/// controller's RTI (`rti`) is slower than that rate
/// ([`crate::link::rti`]).
pub fn rti_advice(rec: &Recommendation, rti: RtiTiming) -> Option<String> {
    let rate = rec
        .rate_hz
        .filter(|_| rec.mode == Some(CyclicMode::Dpram.name()))?;
    rti.slower_than(Duration::from_secs_f64(1.0 / f64::from(rate)))
        .map(|slow| slow.to_string())
}

/// The deadline an exchange with round trips `s` needs: its p99.9 × 1.25
/// plus 50 µs, rounded up to 10 µs.
pub fn needed_deadline_us(s: &Stats) -> u64 {
    let need = s.p99_9_us * 1.25 + 50.0;
    ((need / 10.0).ceil() * 10.0) as u64
}

/// The rule (docs/operator.md, "Commissioning: `probe`"): each measured
/// mode needs [`needed_deadline_us`]; the mode needing less wins (dpram
/// only with a usable DPRAM); the rate is the fastest of [`RATES_HZ`]
/// whose period gives that deadline at most [`EXCHANGE_SHARE`] of it.
pub fn recommend(ascii: &Stats, dpram: Option<&Stats>) -> Recommendation {
    let ascii_need = needed_deadline_us(ascii);
    let (mode, need) = match dpram.map(needed_deadline_us) {
        Some(d) if d < ascii_need => (CyclicMode::Dpram, d),
        _ => (CyclicMode::Ascii, ascii_need),
    };
    let rate = RATES_HZ
        .into_iter()
        .filter(|r| (MIN_RATE_HZ..=MAX_RATE_HZ).contains(r))
        .find(|&r| need as f64 <= EXCHANGE_SHARE * 1e6 / f64::from(r));
    let dpram_text = dpram.map_or("not measured (no usable DPRAM)".to_string(), |d| {
        format!(
            "p99.9 {:.0} µs, needs {} µs",
            d.p99_9_us,
            needed_deadline_us(d)
        )
    });
    let base = format!(
        "ascii p99.9 {:.0} µs, needs {ascii_need} µs; dpram {dpram_text} (need = p99.9 × 1.25 + 50 µs, to 10 µs); {} needs less",
        ascii.p99_9_us,
        mode.name()
    );
    match rate {
        Some(r) => Recommendation {
            mode: Some(mode.name()),
            rate_hz: Some(r),
            exchange_deadline_us: Some(need),
            reason: format!(
                "{base}; {r} Hz is the fastest of {RATES_HZ:?} whose period ({} µs) gives {need} µs at most {:.0} % of it",
                1_000_000 / r,
                EXCHANGE_SHARE * 100.0
            ),
            rti: None,
        },
        None => Recommendation {
            mode: Some(mode.name()),
            rate_hz: None,
            exchange_deadline_us: None,
            reason: format!(
                "{base}; even {} Hz leaves under {need} µs in {:.0} % of its period: this link is too slow for the loop",
                RATES_HZ[RATES_HZ.len() - 1],
                EXCHANGE_SHARE * 100.0
            ),
            rti: None,
        },
    }
}

/// Runs the probe.
pub fn execute(args: &ProbeArgs) -> Result<ProbeReport, ProbeError> {
    if args.samples < 10 {
        return Err(ProbeError::Samples(args.samples));
    }
    let config = match &args.config {
        Some(path) => Config::load(path)?,
        None => Config::parse(
            crate::harness::EMBEDDED_CONFIG,
            std::path::Path::new("config/hcm-gateway.toml (embedded)"),
        )?,
    };
    probe(&args.umac, &config, args.samples).map_err(|source| ProbeError::Link {
        address: args.umac.clone(),
        source,
    })
}

/// Probes the controller at `address` against `config`, timing `samples`
/// round trips of each exchange.
pub fn probe(address: &str, config: &Config, samples: usize) -> Result<ProbeReport, LinkError> {
    let timeout = Duration::from_millis(config.umac.connect_timeout_ms);
    let (_, mut conn) = crate::link::setup::connect(address, timeout)?;
    framing::flush(&mut conn, timeout)?;
    let found = framing::read(&mut conn, timeout)?;
    framing::flush(&mut conn, timeout)?;
    let mut report = ProbeReport {
        address: address.to_string(),
        wrote_nothing: true,
        handshake: HandshakeReport {
            i3: Some(found.i3),
            i4: Some(found.i4),
            i5: None,
            i6: Some(found.i6),
            as_needed: found == WANTED,
        },
        stopped: None,
        identity: None,
        timing: None,
        dpram: None,
        slots: None,
        round_trip: None,
        recommendation: None,
    };
    if found != WANTED {
        report.stopped = Some(handshake_stop(found));
        return Ok(report);
    }

    let identity = crate::link::identify(&mut conn, timeout)?;
    let accepted = crate::link::check_identity(&identity, &config.umac.accepted_cids).is_ok();
    report.identity = Some(IdentityReport {
        identity,
        accepted,
        accepted_cids: config.umac.accepted_cids.clone(),
    });

    let values = integers(&mut conn, "I10 I8 I7 I24 I4904 RHY:$00003F", timeout)?;
    let [i10, i8, i7, i24, i4904, y3f] = [0, 1, 2, 3, 4, 5].map(|k| values[k]);
    let rti = RtiTiming { i10, i8 };
    report.timing = Some(TimingReport {
        i10,
        i8,
        i7,
        servo_hz: rti.servo_hz(),
        rti_hz: rti.rti_hz(),
        servo_counter_hz: servo_counter_hz(&mut conn, timeout)?,
        servo_counter_window_ms: CLOCK_WINDOW.as_millis() as u64,
    });
    let dpram = dpram_report(i24, i4904, y3f, config);

    let slots = Slots::new(&config.umac, &config.axes);
    let vars: Vec<AxisVars> = config.axes.iter().map(AxisVars::new).collect();
    let trip = TripLimit::new(config.umac.watchdog.trip_ms, i10);
    let plan = Plan::new(
        config.umac.cyclic_mode,
        &slots,
        &config.axes,
        &vars,
        &config.umac.dpram,
        trip,
    );
    let survey = survey::survey(&mut conn, &plan, timeout)?;
    report.handshake.i5 = Some(survey.i5);
    let count = |h: Holding| survey.slots.iter().filter(|s| s.holding == h).count();
    report.slots = Some(SlotsReport {
        mode: config.umac.cyclic_mode.name(),
        free: count(Holding::Free),
        own: count(Holding::Own),
        foreign: count(Holding::Foreign),
        set_up_would_proceed: survey.first_foreign().is_none(),
        survey: survey.clone(),
    });

    let (line, queries) = cyclic_line(&vars, &slots)?;
    let ascii = time(samples, || {
        let request =
            Request::get_response(&line[..]).map_err(|e| LinkError::Protocol(e.to_string()))?;
        let done = conn.transact(&request, timeout)?;
        let error = done
            .text(conn.reply())
            .and_then(|t| t.error().map(|e| e.to_string()));
        match (done, error) {
            (_, Some(error)) => Err(LinkError::Controller {
                command: "the cyclic line (reads only)".into(),
                error,
            }),
            (Completed::Text { .. }, None) => Ok(()),
            (other, None) => Err(LinkError::UnexpectedReply {
                request: "the cyclic line".into(),
                detail: format!("{other:?}"),
            }),
        }
    })?;
    let dpram_stats = if dpram.usable {
        let d = &config.umac.dpram;
        let offset = |addr| {
            pmac_protocol::dpram::byte_offset_from(d.base, addr)
                .ok_or_else(|| LinkError::Protocol(format!("${addr:06X} is out of GETMEM's reach")))
        };
        let reads = [
            Request::<&[u8]>::get_mem(offset(d.output_block)?, 4 * OUTPUT_WORDS as u16),
            Request::<&[u8]>::get_mem(offset(d.feedback_block)?, 4 * FEEDBACK_WORDS as u16),
        ]
        .map(|r| r.map_err(|e| LinkError::Protocol(e.to_string())));
        let [out, fb] = reads;
        let (out, fb) = (out?, fb?);
        Some(time(samples, || {
            for r in [&out, &fb] {
                match conn.transact(r, timeout)? {
                    Completed::Memory(_) => {}
                    other => {
                        return Err(LinkError::UnexpectedReply {
                            request: "GETMEM".into(),
                            detail: format!("{other:?}"),
                        })
                    }
                }
            }
            Ok(())
        })?)
    } else {
        None
    };
    report.dpram = Some(dpram);
    let mut recommendation = recommend(&ascii, dpram_stats.as_ref());
    recommendation.rti = rti_advice(&recommendation, rti);
    report.recommendation = Some(recommendation);
    report.round_trip = Some(RoundTrips {
        ascii,
        ascii_queries: queries,
        dpram: dpram_stats,
    });
    Ok(report)
}

/// The stop when the handshake is not the gateway's framing.
fn handshake_stop(found: Handshake) -> String {
    format!(
        "the controller's handshake is {found}, not the {WANTED} the gateway reads; the probe writes nothing, so it reads no further (the daemon's set-up sets them; another tool connected now may have changed them)"
    )
}

/// The values of `query`'s integers (hex for `RH…`).
fn integers(conn: &mut Connection, query: &str, timeout: Duration) -> Result<Vec<u32>, LinkError> {
    let text = conn.command(query, timeout)?;
    let words: Vec<&str> = query.split_whitespace().collect();
    let values: Option<Vec<u32>> = text
        .lines()
        .zip(&words)
        .map(|(line, word)| {
            let line = line.trim();
            if word.starts_with("RH") {
                u32::from_str_radix(line.trim_start_matches('$'), 16).ok()
            } else {
                parse_number(line.as_bytes())
                    .ok()
                    .and_then(|n| n.as_i64())
                    .and_then(|v| u32::try_from(v).ok())
            }
        })
        .collect();
    values
        .filter(|v| v.len() == words.len())
        .ok_or_else(|| LinkError::UnexpectedReply {
            request: query.into(),
            detail: format!("{text:?} is not {} unsigned numbers", words.len()),
        })
}

/// The servo counter's rate over [`CLOCK_WINDOW`].
fn servo_counter_hz(conn: &mut Connection, timeout: Duration) -> Result<f64, LinkError> {
    let read = |conn: &mut Connection| {
        let v = integers(conn, "RHX:$000000", timeout)?;
        Ok::<_, LinkError>((Instant::now(), v[0]))
    };
    let (t0, c0) = read(conn)?;
    std::thread::sleep(CLOCK_WINDOW);
    let (t1, c1) = read(conn)?;
    let counts = c1.wrapping_sub(c0) & 0xFF_FFFF;
    Ok(f64::from(counts) / (t1 - t0).as_secs_f64())
}

fn dpram_report(i24: u32, i4904: u32, y3f: u32, config: &Config) -> DpramReport {
    let found: Result<DpramPresence, _> = dpram_presence::interpret(i24, i4904, y3f);
    let (configured, usable) = match &found {
        Ok(p) => match crate::link::dpram::check_presence(*p, &config.umac.dpram) {
            Ok(()) => (
                "[umac.dpram] fits it: both blocks in its user space".to_string(),
                true,
            ),
            Err(e) => (e.to_string(), false),
        },
        Err(e) => (e.to_string(), false),
    };
    DpramReport {
        i24,
        i4904,
        y3f,
        present: found.is_ok(),
        base: found.as_ref().ok().map(|p| p.base),
        words: found.as_ref().ok().map(DpramPresence::words),
        bytes: found.as_ref().ok().map(DpramPresence::bytes),
        configured,
        usable,
    }
}

/// The ascii mode's cyclic line with its writes turned into reads: per
/// axis its DAC and amplifier enable, the heartbeat and marker, then the
/// encoders, ADCs, flag words, scan counter, latch and canary the exchange
/// reads. Returns the line and its number of queries.
fn cyclic_line(vars: &[AxisVars], slots: &Slots) -> Result<(Vec<u8>, usize), LinkError> {
    let mut names: Vec<String> = Vec::new();
    for v in vars {
        names.push(v.dac.clone());
        names.push(v.amp_enable.clone());
    }
    names.push(slots.p(PVar::Heartbeat));
    names.push(slots.p(PVar::Marker));
    names.extend(vars.iter().map(|v| v.encoder.clone()));
    names.extend(vars.iter().map(|v| v.adc.clone()));
    names.extend(vars.iter().map(|v| v.flags.clone()));
    names.extend([PVar::Scans, PVar::Latch, PVar::Canary].map(|p| slots.p(p)));
    let mut buf = Vec::with_capacity(1024);
    let mut line = CommandLine::new(&mut buf, 1024);
    for n in &names {
        line.query(n)
            .map_err(|e| LinkError::Protocol(e.to_string()))?;
    }
    let bytes = line.as_bytes().to_vec();
    Ok((bytes, names.len()))
}

/// `samples` timings of `exchange`.
fn time(
    samples: usize,
    mut exchange: impl FnMut() -> Result<(), LinkError>,
) -> Result<Stats, LinkError> {
    let mut times = Vec::with_capacity(samples);
    for _ in 0..samples {
        let start = Instant::now();
        exchange()?;
        times.push(start.elapsed());
    }
    Ok(Stats::of(&mut times))
}

impl fmt::Display for ProbeReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "hcm-gateway probe of {} (read-only: nothing was written)",
            self.address
        )?;
        let h = &self.handshake;
        let show = |v: Option<u8>| v.map_or("?".to_string(), |v| v.to_string());
        writeln!(
            f,
            "handshake     I3 = {}, I4 = {}, I5 = {}, I6 = {}: {}",
            show(h.i3),
            show(h.i4),
            h.i5.map_or("?".to_string(), |v| v.to_string()),
            show(h.i6),
            if h.as_needed {
                "the framing the gateway reads"
            } else {
                "NOT the framing the gateway reads (I3=2 I4=0 I6=1)"
            }
        )?;
        if let Some(stop) = &self.stopped {
            return writeln!(f, "stopped       {stop}");
        }
        if let Some(id) = &self.identity {
            writeln!(
                f,
                "identity      {}: {} (umac.accepted_cids = {:?})",
                id.identity,
                if id.accepted {
                    "accepted".to_string()
                } else {
                    format!(
                        "REFUSED; to accept it, add {} to umac.accepted_cids",
                        id.identity.cid
                    )
                },
                id.accepted_cids
            )?;
        }
        if let Some(t) = &self.timing {
            writeln!(
                f,
                "timing        I10 = {} (servo {:.1} Hz), I8 = {} (RTI every {} servo cycles, {:.1} Hz), I7 = {}",
                t.i10,
                t.servo_hz,
                t.i8,
                t.i8 + 1,
                t.rti_hz,
                t.i7
            )?;
            writeln!(
                f,
                "              servo counter X:$000000 measured {:.1} Hz over {} ms{}",
                t.servo_counter_hz,
                t.servo_counter_window_ms,
                if t.servo_counter_hz == 0.0 {
                    " (stood still: a stopped clock, e.g. sim-umac in lockstep)"
                } else {
                    ""
                }
            )?;
        }
        if let Some(d) = &self.dpram {
            match (d.base, d.words, d.bytes) {
                (Some(base), Some(words), Some(bytes)) => writeln!(
                    f,
                    "dpram         present at ${base:06X}, {words} words ({bytes} bytes); {}",
                    d.configured
                )?,
                _ => writeln!(
                    f,
                    "dpram         none usable (I24 = ${:06X}, I4904 = ${:06X}, Y:$3F = ${:06X}): {}",
                    d.i24, d.i4904, d.y3f, d.configured
                )?,
            }
        }
        if let Some(s) = &self.slots {
            writeln!(
                f,
                "slots ({})  {} free, {} the gateway's own, {} somebody else's; a set-up {}",
                s.mode,
                s.free,
                s.own,
                s.foreign,
                if s.set_up_would_proceed {
                    "would proceed"
                } else {
                    "would refuse"
                }
            )?;
            for slot in &s.survey.slots {
                let listed = slot.slot.starts_with("PLC") || slot.holding == Holding::Foreign;
                if listed {
                    writeln!(
                        f,
                        "  {:<8} {:<8} {}{}",
                        slot.slot,
                        format!("{:?}", slot.holding).to_lowercase(),
                        slot.holds,
                        if slot.written {
                            String::new()
                        } else {
                            " (this mode only stops it, if it is the gateway's)".to_string()
                        }
                    )?;
                }
            }
        }
        if let Some(r) = &self.round_trip {
            writeln!(
                f,
                "round trip    {} samples       p50      p99    p99.9      max (µs)",
                r.ascii.samples
            )?;
            let row = |f: &mut fmt::Formatter<'_>, name: &str, s: &Stats| {
                writeln!(
                    f,
                    "  {name:<24} {:>8.0} {:>8.0} {:>8.0} {:>8.0}",
                    s.p50_us, s.p99_us, s.p99_9_us, s.max_us
                )
            };
            row(
                f,
                &format!("ascii line ({} reads)", r.ascii_queries),
                &r.ascii,
            )?;
            if let Some(d) = &r.dpram {
                row(f, "dpram exchange", d)?;
            }
        }
        if let Some(rec) = &self.recommendation {
            match (rec.mode, rec.rate_hz, rec.exchange_deadline_us) {
                (Some(mode), Some(rate), Some(deadline)) => writeln!(
                    f,
                    "recommended   umac.cyclic_mode = \"{mode}\", rt.rate_hz = {rate}, umac.exchange_deadline_us = {deadline}"
                )?,
                _ => writeln!(f, "recommended   nothing: the link is too slow")?,
            }
            writeln!(f, "  because {}", rec.reason)?;
            if let Some(rti) = &rec.rti {
                writeln!(f, "  and       {rti}")?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(p99_9_us: f64) -> Stats {
        Stats {
            samples: 1000,
            p50_us: p99_9_us / 2.0,
            p99_us: p99_9_us,
            p99_9_us,
            max_us: p99_9_us,
        }
    }

    #[test]
    fn percentiles_are_nearest_rank() {
        let mut t: Vec<Duration> = (1..=1000).map(Duration::from_micros).collect();
        let s = Stats::of(&mut t);
        assert_eq!(
            (s.p50_us, s.p99_us, s.p99_9_us, s.max_us),
            (500.0, 990.0, 999.0, 1000.0)
        );
    }

    #[test]
    fn the_rule_picks_the_cheaper_mode_and_the_fastest_rate_that_fits() {
        // 200 µs: needs 300 µs, inside 60 % of 2 kHz's 500 µs.
        let r = recommend(&stats(200.0), None);
        assert_eq!(
            (r.mode, r.rate_hz, r.exchange_deadline_us),
            (Some("ascii"), Some(2000), Some(300))
        );
        // 400 µs ascii (needs 550) against 100 µs dpram (needs 180).
        let r = recommend(&stats(400.0), Some(&stats(100.0)));
        assert_eq!(
            (r.mode, r.rate_hz, r.exchange_deadline_us),
            (Some("dpram"), Some(2000), Some(180))
        );
        let r = recommend(&stats(400.0), None);
        assert_eq!((r.rate_hz, r.exchange_deadline_us), (Some(1000), Some(550)));
        let r = recommend(&stats(5000.0), None);
        assert_eq!(r.rate_hz, None);
        assert!(r.reason.contains("too slow"), "{}", r.reason);
    }

    #[test]
    fn dpram_at_a_rate_above_the_rti_comes_with_the_i8_to_set() {
        let factory = RtiTiming {
            i10: 3_713_992,
            i8: 2,
        };
        // dpram at 2 kHz: even every servo cycle (2258.6 Hz) will do, I8 = 0.
        let dpram = recommend(&stats(400.0), Some(&stats(100.0)));
        let advice = rti_advice(&dpram, factory).expect("752.9 Hz < 2 kHz");
        assert!(advice.contains("set I8 = 0 on the UMAC"), "{advice}");
        assert_eq!(rti_advice(&dpram, RtiTiming { i8: 0, ..factory }), None);
        // ascii does not use PLC 0.
        let ascii = recommend(&stats(200.0), None);
        assert_eq!(rti_advice(&ascii, factory), None);
    }
}
