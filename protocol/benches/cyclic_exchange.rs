//! One typical cyclic exchange of the daemon's ASCII mode: a ~300-byte
//! batched line (8 DAC writes, 48 queries) and its ~400-byte reply,
//! through the client exchange and through the server decoder/encoder,
//! against a baseline that only copies the same bytes; the client's
//! encoding and decoding halves are also measured apart. After the run it
//! prints exchanges per second and the ratio to the baseline.
//!
//! `cargo bench -p pmac-protocol --bench cyclic_exchange`

use std::hint::black_box;
use std::path::PathBuf;

use bytes::{Bytes, BytesMut};
use criterion::{criterion_group, Criterion, Throughput};
use pmac_protocol::ascii::{parse_values, CommandLine, Number, Value};
use pmac_protocol::text::TextReplyBuilder;
use pmac_protocol::{Exchange, Reply, Request, RequestDecoder, Step, MAX_REQUEST_LEN};

const AXES: usize = 8;
const QUERIES_PER_AXIS: usize = 6;
const QUERIES: usize = AXES * QUERIES_PER_AXIS;

/// Writes one cycle's line: per axis its DAC, then encoder, ADC,
/// position, velocity, flag word and following error queries.
fn build_line(line: &mut CommandLine<'_>, names: &Names, dac: &[i64; AXES]) {
    for (axis, value) in dac.iter().enumerate() {
        line.assign(&names.dac[axis], Value::Int(*value)).unwrap();
        for query in &names.queries[axis] {
            line.query(query).unwrap();
        }
    }
}

struct Names {
    dac: Vec<String>,
    queries: Vec<Vec<String>>,
}

fn names() -> Names {
    Names {
        dac: (1..=AXES).map(|n| format!("M{n}02")).collect(),
        queries: (1..=AXES)
            .map(|n| {
                vec![
                    format!("M{n}01"),
                    format!("M{n}05"),
                    format!("#{n}P"),
                    format!("#{n}V"),
                    format!("M{n}30"),
                    format!("#{n}F"),
                ]
            })
            .collect(),
    }
}

fn reply_bytes() -> Bytes {
    let mut builder = TextReplyBuilder::new();
    for axis in 0..AXES as i64 {
        builder
            .line(format!("{}", -8_123_456 + axis * 1111).as_bytes())
            .line(format!("{}", -12_345 + axis).as_bytes())
            .line(format!("{:.4}", 123_456.789_1 + axis as f64).as_bytes())
            .line(format!("{:.4}", -12.345_6 * axis as f64).as_bytes())
            .line(format!("{}", 10_485_760 + axis).as_bytes())
            .line(format!("{:.4}", -0.123_4 * axis as f64).as_bytes());
    }
    builder.finish_ok()
}

fn benches(c: &mut Criterion) {
    let names = names();
    let dac = [-12_345, 23_456, -345, 4_567, 32_767, -32_768, 0, 17];
    let reply = reply_bytes();
    let mut line_buf = Vec::with_capacity(1492);
    let mut line = CommandLine::new(&mut line_buf, 1492);
    build_line(&mut line, &names, &dac);
    let request_wire = Request::get_response(line.as_bytes())
        .unwrap()
        .to_vec()
        .unwrap();
    eprintln!(
        "cyclic exchange: request packet {} bytes (line {}), reply {} bytes, {QUERIES} queries",
        request_wire.len(),
        request_wire.len() - 8,
        reply.len()
    );

    let mut group = c.benchmark_group("cyclic_exchange");
    group.throughput(Throughput::Elements(1));

    let mut packet = [0u8; MAX_REQUEST_LEN];
    let mut reply_buf = Vec::with_capacity(4096);
    let mut values = [Number::Int(0); QUERIES];
    group.bench_function("client", |b| {
        b.iter(|| {
            let mut line = CommandLine::new(&mut line_buf, 1492);
            build_line(&mut line, &names, black_box(&dac));
            let request = Request::get_response(line.as_bytes()).unwrap();
            let (mut exchange, len) = Exchange::start(&request, &mut packet).unwrap();
            black_box(&packet[..len]);
            let Step::Complete(done) = exchange.feed(black_box(&reply), &mut reply_buf).unwrap()
            else {
                unreachable!("one read holds the reply")
            };
            parse_values(&done.text(&reply_buf).unwrap(), &mut values).unwrap();
            black_box(&values);
        })
    });

    group.bench_function("client_encode", |b| {
        b.iter(|| {
            let mut line = CommandLine::new(&mut line_buf, 1492);
            build_line(&mut line, &names, black_box(&dac));
            let request = Request::get_response(line.as_bytes()).unwrap();
            let (exchange, len) = Exchange::start(&request, &mut packet).unwrap();
            black_box((&packet[..len], exchange));
        })
    });

    let reply_request = Request::get_response(&b"M101"[..]).unwrap();
    group.bench_function("client_decode", |b| {
        b.iter(|| {
            let mut exchange = Exchange::new(&reply_request).unwrap();
            let Step::Complete(done) = exchange.feed(black_box(&reply), &mut reply_buf).unwrap()
            else {
                unreachable!("one read holds the reply")
            };
            parse_values(&done.text(&reply_buf).unwrap(), &mut values).unwrap();
            black_box(&values);
        })
    });

    let mut inbound = BytesMut::with_capacity(4096);
    let mut outbound = BytesMut::with_capacity(4096);
    let mut decoder = RequestDecoder::new();
    group.bench_function("server", |b| {
        b.iter(|| {
            inbound.extend_from_slice(black_box(&request_wire));
            let request = decoder.decode(&mut inbound).unwrap().unwrap();
            black_box(&request);
            Reply::Text(reply.clone()).encode_to(&mut outbound).unwrap();
            black_box(&outbound[..]);
            outbound.clear();
        })
    });

    let mut copy_in = vec![0u8; request_wire.len()];
    let mut copy_out = vec![0u8; reply.len()];
    group.bench_function("baseline_memcpy", |b| {
        b.iter(|| {
            copy_in.copy_from_slice(black_box(&request_wire));
            copy_out.copy_from_slice(black_box(&reply));
            black_box((&copy_in, &copy_out));
        })
    });
    group.finish();
}

/// Time per iteration (ns) of a benchmark of this run, from
/// criterion's estimates file.
fn mean_ns(bench: &str) -> Option<f64> {
    let roots = [
        std::env::var_os("CARGO_TARGET_DIR").map(PathBuf::from),
        Some(PathBuf::from("target")),
        Some(PathBuf::from("../target")),
    ];
    roots.into_iter().flatten().find_map(|root| {
        let path = root
            .join("criterion/cyclic_exchange")
            .join(bench)
            .join("new/estimates.json");
        let text = std::fs::read_to_string(path).ok()?;
        let json: serde_json::Value = serde_json::from_str(&text).ok()?;
        // Criterion's headline figure: the slope when it has one, else the mean.
        json["slope"]["point_estimate"]
            .as_f64()
            .or_else(|| json["mean"]["point_estimate"].as_f64())
    })
}

criterion_group!(cyclic, benches);

fn main() {
    cyclic();
    Criterion::default().configure_from_args().final_summary();
    let Some(baseline) = mean_ns("baseline_memcpy") else {
        eprintln!("summary: criterion estimates not found (a filtered or --test run)");
        return;
    };
    for bench in ["client", "client_encode", "client_decode", "server"] {
        if let Some(ns) = mean_ns(bench) {
            println!(
                "summary: {bench}: {ns:.0} ns per exchange = {:.0} exchanges/s; \
                 {:.1}x the memcpy baseline ({baseline:.1} ns)",
                1e9 / ns,
                ns / baseline
            );
        }
    }
}
