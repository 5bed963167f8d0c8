//! The command interpreter on the gateway's cyclic ASCII line: one
//! GETRESPONSE payload of 18 M/P assignments and 27 queries (what
//! `link::cyclic` sends every control period, without its `SIM STEP`),
//! against tokenizing the same line alone (the baseline, same run).
//!
//! Run: `cargo bench -p sim-umac --bench command`.

use criterion::{criterion_group, criterion_main, Criterion};
use sim_umac::command::{execute, Session};
use sim_umac::lex::tokenize;
use sim_umac::machine::Machine;
use sim_umac::SimConfig;
use std::hint::black_box;

/// The cyclic line of an eight-axis gateway (captured from `paper`).
const CYCLE_LINE: &str = "M102=0 M114=0 M202=0 M214=0 M302=0 M314=0 M402=0 M414=0 \
    M502=0 M514=0 M602=0 M614=0 M702=0 M714=0 M802=0 M814=0 P1000=1017 P1010=1407514 \
    M101 M201 M301 M401 M501 M601 M701 M801 M105 M205 M305 M405 M505 M605 M705 M805 \
    M100 M200 M300 M400 M500 M600 M700 M800 P1004 P1006 P1007";

fn cycle_line(c: &mut Criterion) {
    let mut group = c.benchmark_group("cycle_line");
    let mut m = Machine::new(&SimConfig::default(), true);
    let mut s = Session::new(&mut m.controller);
    let reply = execute(&mut m, &mut s, CYCLE_LINE);
    assert_eq!(reply.matches('\r').count(), 27, "{reply:?}");
    group.bench_function("execute", |b| {
        b.iter(|| black_box(execute(&mut m, &mut s, black_box(CYCLE_LINE))))
    });
    group.bench_function("baseline_tokenize", |b| {
        b.iter(|| black_box(tokenize(black_box(CYCLE_LINE))))
    });
    group.finish();
}

criterion_group!(benches, cycle_line);
criterion_main!(benches);
